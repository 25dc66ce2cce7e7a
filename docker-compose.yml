# reachsynth on several processes sharing one PostgreSQL database: two API servers (no workers)
# behind their own ports and N worker processes (README "Running on several machines").
#   docker compose up --build --scale worker=4
#   docker compose run --rm api-1 reachsynth token create --name admin --role admin
# (the API needs bearer tokens: api/service.md "Access control").
# Not run on the development machine (it has no Docker engine); the same topology is tested
# without containers by tests/suite/cluster.rs.
x-reachsynth: &reachsynth
  build: .
  image: reachsynth
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
  environment: &env
    REACHSYNTH_DATABASE_URL: postgres://reachsynth:reachsynth@postgres:5432/reachsynth
    REACHSYNTH_LOG_FORMAT: json
    REACHSYNTH_AUTH: tokens
    # Leases and heartbeats (config/default.toml): a worker that disappears loses its jobs to
    # the others after REACHSYNTH_LEASE_SECONDS.
    REACHSYNTH_LEASE_SECONDS: "30"
    REACHSYNTH_HEARTBEAT_SECONDS: "1"

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: reachsynth
      POSTGRES_PASSWORD: reachsynth
      POSTGRES_DB: reachsynth
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U reachsynth -d reachsynth"]
      interval: 2s
      timeout: 2s
      retries: 30

  api-1:
    <<: *reachsynth
    command: ["reachsynth", "serve", "--workers", "0"]
    ports:
      - "8081:8080"

  api-2:
    <<: *reachsynth
    command: ["reachsynth", "serve", "--workers", "0"]
    ports:
      - "8082:8080"

  worker:
    <<: *reachsynth
    command: ["reachsynth", "worker", "--workers", "auto"]
    environment:
      <<: *env
      # SIGTERM (docker compose stop): stop claiming, let running jobs finish for up to a
      # minute, then hand them back to the queue.
      REACHSYNTH_SHUTDOWN_GRACE_SECONDS: "60"
    stop_grace_period: 75s
    deploy:
      replicas: 2

volumes:
  postgres-data:
