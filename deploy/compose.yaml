# The composition root. One service per container; the launcher (`telelocomotion run|up`)
# reads this same file and runs each `command:` as a local process, so the file is
# exercised on machines without Docker. ${VAR:-default} is interpolated as Compose does.
# CPU placement: the robot side (sim, controller) on TL_CPUS_ROBOT, the human side
# (reference, gateway, pilot) and the recorder on TL_CPUS_HUMAN; "[]" leaves a side to the OS.
# The HMI link: TL_CODEC (tele-v1 | tello-hmi) and TL_CHECKSUM (clean | legacy, the
# tello-hmi reply variant) for the gateway and the pilot alike; TL_HMI_PORT the gateway's
# UDP port (and the pilot's target); TL_CRIO_ADDR the one address the gateway accepts
# packets from (the pilot binds it); TL_HMI_BIND the gateway's bind address.
# Per-service settings of `telelocomotion run|up --set SERVICE.KEY=VALUE` (or --config
# FILE.toml) are appended to that service's command as `--set KEY=VALUE` (deploy/settings.py).
# Scheduling: every service runs SCHED_FIFO at TL_RT_PRIORITY (one priority for all, so
# that none preempts another; 0 = the normal policy). Containers get it as a capability
# (cap_add SYS_NICE, ulimits rtprio), not as root: the image runs as user `tele`.
# CPU placement inside containers: timing.cpus pins each service's threads (TL_CPUS_*);
# to also fence the container, uncomment its `cpuset:` line (the same CPUs, as a string).
#
# Health and order (docs/architecture.md, "Deploy"): each container is healthy once its
# service's liveliness token is alive (`python -m deploy.status --health NAME`; the
# router: once a session to it opens). Every service waits for a healthy router and a
# healthy recorder, so compose stops the recorder after them (and the router last), as
# the launcher's stop waves do. The pilot waits for every service healthy (the start
# gate), and `engage` (profile engage) sends the operator's engage once the pilot is.
# The launcher ignores healthcheck, cap_add, ulimits, user and the `engage` service: it
# runs each command as a local process and uses its own start gate (timing.wait_for_start).
#
#   docker compose -f deploy/compose.yaml --profile pilot --profile engage up   # virtual pilot
#   docker compose -f deploy/compose.yaml up                                   # a real cRIO
name: telelocomotion

x-service: &service
  image: telelocomotion:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  network_mode: host
  restart: "no"
  stop_grace_period: 5s
  user: "${TL_UID:-1000}:${TL_GID:-1000}"
  cap_add: [SYS_NICE]
  ulimits:
    rtprio: 99  # SCHED_FIFO up to TL_RT_PRIORITY without root
    memlock: -1  # room to lock pages, should a service mlock
  environment:
    OMP_NUM_THREADS: "1"

x-health: &health
  interval: 2s
  timeout: 8s
  retries: 5
  start_period: 60s  # MuJoCo and the QP take a while to build on a small host

x-after-recorder: &after-recorder
  router: {condition: service_healthy}
  recorder: {condition: service_healthy}

services:
  router:
    <<: *service
    command: >-
      python -m deploy.router --listen ${TL_ROUTER_LISTEN:-tcp/127.0.0.1:7447}
      --rt-priority ${TL_RT_PRIORITY:-1}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, router, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  recorder:
    <<: *service
    depends_on:
      router: {condition: service_healthy}
    volumes: ["../runs:/app/runs"]
    # cpuset: "1"
    command: >-
      python -m services.recorder --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_HUMAN:-[1]}
      --set recorder.path="${TL_OUT:-runs/latest}/session.mcap"
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, recorder, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  sim:
    <<: *service
    depends_on: *after-recorder
    # cpuset: "0"
    command: >-
      python -m services.sim --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_ROBOT:-[0]}
      --set timing.wait_for_start=${TL_WAIT_FOR_START:-false}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, sim, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  controller:
    <<: *service
    depends_on: *after-recorder
    # cpuset: "0"
    command: >-
      python -m services.controller --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_ROBOT:-[0]}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, controller, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  reference:
    <<: *service
    depends_on: *after-recorder
    # cpuset: "1"
    command: >-
      python -m services.reference --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_HUMAN:-[1]}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, reference, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  hmi_gateway:
    <<: *service
    depends_on: *after-recorder
    # cpuset: "1"
    command: >-
      python -m services.hmi_gateway --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_HUMAN:-[1]}
      --set udp.bind_port=${TL_HMI_PORT:-54003}
      --set udp.bind_host="${TL_HMI_BIND:-0.0.0.0}"
      --set 'udp.allow=["${TL_CRIO_ADDR:-127.0.0.1}"]'
      --set codec.name="${TL_CODEC:-tele-v1}"
      --set codec.checksum="${TL_CHECKSUM:-clean}"
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, hmi_gateway, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  pilot:
    <<: *service
    profiles: [pilot]
    depends_on:  # the start gate: the pilot (a clock) only once every service is up
      <<: *after-recorder
      sim: {condition: service_healthy}
      controller: {condition: service_healthy}
      reference: {condition: service_healthy}
      hmi_gateway: {condition: service_healthy}
    # cpuset: "1"
    command: >-
      python -m services.pilot --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_HUMAN:-[1]}
      --set pilot.scenario="${TL_SCENARIO:-velocity-tracking}"
      --set udp.gateway_port=${TL_HMI_PORT:-54003}
      --set udp.gateway_host="${TL_HMI_HOST:-127.0.0.1}"
      --set udp.bind_host="${TL_CRIO_ADDR:-127.0.0.1}"
      --set codec.name="${TL_CODEC:-tele-v1}"
      --set codec.checksum="${TL_CHECKSUM:-clean}"
      --set timing.wait_for_start=${TL_WAIT_FOR_START:-false}
    healthcheck:
      <<: *health
      test: [CMD, python, -m, deploy.status, --health, pilot, --router, "${TL_ROUTER:-tcp/127.0.0.1:7447}"]

  # The operator's engage, once the pilot is up (what `telelocomotion run` sends before
  # the clocks start). Compose only: the launcher sends its own.
  engage:
    <<: *service
    profiles: [engage]
    depends_on:
      pilot: {condition: service_healthy}
    healthcheck: {disable: true}  # a one-shot: it exits once the reference answers
    command: python -m deploy.cli ctl reference engage --router ${TL_ROUTER:-tcp/127.0.0.1:7447} --timeout 10
