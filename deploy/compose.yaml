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
# that none preempts another; 0 = the normal policy). Containers need SYS_NICE for it.
#
#   docker compose -f deploy/compose.yaml --profile pilot up      # whole stack, virtual pilot
#   docker compose -f deploy/compose.yaml up                      # with a real cRIO
name: telelocomotion

x-service: &service
  image: telelocomotion:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  network_mode: host
  restart: "no"
  stop_grace_period: 5s
  cap_add: [SYS_NICE]
  environment:
    OMP_NUM_THREADS: "1"

services:
  router:
    <<: *service
    command: python -m deploy.router --listen ${TL_ROUTER_LISTEN:-tcp/127.0.0.1:7447}

  recorder:
    <<: *service
    depends_on: [router]
    volumes: ["../runs:/app/runs"]
    command: >-
      python -m services.recorder --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_HUMAN:-[1]}
      --set recorder.path="${TL_OUT:-runs/latest}/session.mcap"

  sim:
    <<: *service
    depends_on: [router]
    command: >-
      python -m services.sim --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_ROBOT:-[0]}
      --set timing.wait_for_start=${TL_WAIT_FOR_START:-false}

  controller:
    <<: *service
    depends_on: [router]
    command: >-
      python -m services.controller --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_ROBOT:-[0]}

  reference:
    <<: *service
    depends_on: [router]
    command: >-
      python -m services.reference --mode ${TL_MODE:-lockstep} --connect ${TL_ROUTER:-tcp/127.0.0.1:7447}
      --listen ${TL_PEER_LISTEN:-tcp/127.0.0.1:0}
      --set timing.rt_priority=${TL_RT_PRIORITY:-1}
      --set timing.cpus=${TL_CPUS_HUMAN:-[1]}

  hmi_gateway:
    <<: *service
    depends_on: [router]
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

  pilot:
    <<: *service
    profiles: [pilot]
    depends_on: [router, hmi_gateway]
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
