# One image for every service; compose.yaml picks the command.
FROM python:3.11-slim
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
CMD ["python", "-m", "deploy.router"]
