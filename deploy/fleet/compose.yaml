# Several motiond daemons sharing one PostgreSQL (issue 13), for a bench
# with two robot computers simulated on one host. In production each
# motiond runs on the computer its robots are wired to (the RT thread must
# run next to them) and PostgreSQL on a third machine or as a managed
# service; see deploy/fleet/README.md. Checked by
# `cargo test -p motion-server --test deploy_k8s` (structure, variables).
#
#   podman build -t motion/motiond:0.1.0 -f deploy/Containerfile .
#   MOTION_DB_PASSWORD=change-me podman compose -f deploy/fleet/compose.yaml up
name: motion-fleet

services:
  postgres:
    image: docker.io/library/postgres:15
    environment:
      POSTGRES_USER: motion
      POSTGRES_DB: motion
      POSTGRES_PASSWORD: ${MOTION_DB_PASSWORD:?set MOTION_DB_PASSWORD}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "motion", "-d", "motion"]
      interval: 2s
      timeout: 2s
      retries: 30

  # One daemon per robot computer: its own id, its own built-in simulated
  # robot name, the address clients reach it at. Both read and write the
  # one library, fleet view, tokens and audit in PostgreSQL.
  motiond-a:
    image: motion/motiond:0.1.0
    depends_on:
      postgres:
        condition: service_healthy
    command: ["--config", "/etc/motion/motiond.toml"]
    environment:
      MOTION_DATABASE: postgres://motion:${MOTION_DB_PASSWORD}@postgres:5432/motion
      MOTION_DAEMON_ID: cell-a
      MOTION_ADVERTISE: http://localhost:50051
      MOTION_SIM_ROBOT: sim-a
      # Real-time threads on CPU 1 of this host (keep CPU 0 for the rest).
      MOTION_RT_CPUS: "1"
    ports:
      - "50051:50051"
    # SCHED_FIFO for the RT threads needs CAP_SYS_NICE and an rtprio limit.
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: 40
      memlock: -1

  motiond-b:
    image: motion/motiond:0.1.0
    depends_on:
      postgres:
        condition: service_healthy
    command: ["--config", "/etc/motion/motiond.toml"]
    environment:
      MOTION_DATABASE: postgres://motion:${MOTION_DB_PASSWORD}@postgres:5432/motion
      MOTION_DAEMON_ID: cell-b
      MOTION_ADVERTISE: http://localhost:50052
      MOTION_SIM_ROBOT: sim-b
      MOTION_RT_CPUS: "1"
    ports:
      - "50052:50051"
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: 40
      memlock: -1

volumes:
  pgdata: {}
