# One image for every service; compose.yaml picks the command (and the healthcheck's service).
# BASE: a lab without Docker Hub passes an equivalent local image (Debian bookworm,
# python 3.11 with `python` and `pip` on PATH): `--build-arg BASE=local/python:3.11-slim`
# (docs/architecture.md, "Container build, measured", shows how to make one).
ARG BASE=python:3.11-slim
FROM ${BASE}
ENV PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1 MUJOCO_GL=osmesa
RUN apt-get update && apt-get install -y --no-install-recommends libosmesa6 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
COPY deploy ./deploy
COPY bench ./bench
COPY telelocomotion ./telelocomotion
RUN pip install --no-cache-dir .
# /app first on sys.path, for the `telelocomotion` script too (a console script puts its
# bin/ dir there, not the cwd): else the launcher's ROOT is site-packages and `run`
# writes runs/ under it (PermissionError as user tele), not to /app/runs.
ENV PYTHONPATH=/app
# Not root: a service needs no privilege but SCHED_FIFO, which compose grants as a
# capability (cap_add SYS_NICE, ulimits rtprio). uid 1000 by default, so that the
# recorder's bind-mounted runs/ folder is the host user's; `--build-arg UID=$(id -u)`.
ARG UID=1000
ARG GID=1000
RUN groupadd --gid "$GID" tele && useradd --uid "$UID" --gid "$GID" --create-home tele \
    && mkdir -p /app/runs && chown tele:tele /app/runs
USER tele
# Healthy = the service's liveliness token is alive on the router (the router itself:
# a session to it opens). TL_SERVICE and TL_ROUTER are set per container by compose.yaml.
ENV TL_SERVICE=router TL_ROUTER=tcp/127.0.0.1:7447
HEALTHCHECK --interval=5s --timeout=8s --start-period=60s --retries=3 \
    CMD python -m deploy.status --health "$TL_SERVICE" --router "$TL_ROUTER"
CMD ["python", "-m", "deploy.router"]
