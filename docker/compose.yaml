# docker compose -f docker/compose.yaml up -d   (from the repository root)
# Captures under ./captures can be submitted by server path: mocap submit /captures/NAME --server-path
services:
  mocap:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: mocap
    command: ["--workers", "2", "--capture-root", "/captures"]
    ports:
      - "50051:50051"
    volumes:
      - mocap-data:/data
      - ../captures:/captures:ro
    stop_signal: SIGTERM
    stop_grace_period: 60s
    restart: unless-stopped
volumes:
  mocap-data:
