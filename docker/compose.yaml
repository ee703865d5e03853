# ridewatch with PostgreSQL; secrets come from the environment, none is in this file:
#   export RIDEWATCH_ADMIN_TOKEN=$(openssl rand -hex 24) RIDEWATCH_DB_PASSWORD=$(openssl rand -hex 24)
#   export RIDEWATCH_SESSION_SECRET=$(openssl rand -hex 32)
#   docker compose -f docker/compose.yaml up
# db -> migrate (one shot: `ridewatch db upgrade`) -> api (HTTP) and worker (analysis), each
# with a healthcheck. The api and workers refuse a schema behind head, so they start only after
# the migration has completed. The api's two workers share RIDEWATCH_SESSION_SECRET (serve
# refuses several workers without it: each would sign dashboard sessions with its own).
x-ridewatch: &ridewatch
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: &ridewatch-env
    RIDEWATCH_DATABASE_URL: postgresql+psycopg://ridewatch@db/ridewatch
    PGPASSWORD: ${RIDEWATCH_DB_PASSWORD:?set RIDEWATCH_DB_PASSWORD, the database password}

services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: ridewatch
      POSTGRES_PASSWORD: ${RIDEWATCH_DB_PASSWORD:?set RIDEWATCH_DB_PASSWORD, the database password}
      POSTGRES_DB: ridewatch
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "ridewatch"]
      interval: 5s
      retries: 10

  migrate:
    <<: *ridewatch
    command: ["ridewatch", "db", "upgrade"]
    depends_on:
      db:
        condition: service_healthy
    restart: "no"
    healthcheck:
      disable: true

  api:
    <<: *ridewatch
    command: ["ridewatch", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2",
              "--timeout-keep-alive", "5", "--limit-concurrency", "1000"]
    depends_on:
      migrate:
        condition: service_completed_successfully
    environment:
      <<: *ridewatch-env
      RIDEWATCH_ADMIN_TOKEN: ${RIDEWATCH_ADMIN_TOKEN:?set an admin token of 24+ characters}
      RIDEWATCH_SESSION_SECRET: ${RIDEWATCH_SESSION_SECRET:?set a session secret of 32+ characters}
      RIDEWATCH_WORKER_IN_PROCESS: "false"  # analysis runs in the worker service below
    healthcheck:  # ready: the database answers and its schema is at head
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 3s
      retries: 3
    ports:
      - "127.0.0.1:8000:8000"
    restart: unless-stopped

  worker:
    <<: *ridewatch
    command: ["ridewatch", "worker"]
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:  # the worker opens no port: check that its database answers at head
      test: ["CMD", "ridewatch", "db", "current"]
      interval: 30s
      timeout: 10s
      retries: 3
    restart: unless-stopped
    deploy:
      replicas: 2  # claims keep workers off each other's vehicles; scale with --scale worker=N

  retention:  # run on demand or from cron: docker compose run --rm retention
    <<: *ridewatch
    command: ["ridewatch", "retention", "apply"]
    environment:
      <<: *ridewatch-env
      RIDEWATCH_RETENTION_DAYS: "90"
    depends_on:
      migrate:
        condition: service_completed_successfully
    profiles: ["maintenance"]
    healthcheck:
      disable: true

volumes:
  pgdata:
