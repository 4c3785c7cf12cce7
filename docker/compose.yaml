# A coordinator with its database on a volume, and workers that scale:
#   docker compose -f docker/compose.yaml up --build --scale worker=4
#   docker compose -f docker/compose.yaml exec coordinator evoadapt submit --coordinator http://localhost:50051 --seeds 1,2,3
services:
  coordinator:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: evoadapt:latest
    command: ["coordinator", "--db", "/data/evoadapt.db", "--listen", "0.0.0.0:50051"]
    volumes:
      - evoadapt-data:/data
    ports:
      - "50051:50051"
    healthcheck:
      test: ["CMD", "evoadapt", "runs", "--coordinator", "http://127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 3
    stop_grace_period: 30s
  worker:
    image: evoadapt:latest
    command: ["worker", "--coordinator", "http://coordinator:50051"]
    depends_on:
      coordinator:
        condition: service_healthy
    restart: unless-stopped
    stop_grace_period: 30s
volumes:
  evoadapt-data:
