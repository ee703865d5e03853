# ridewatch with PostgreSQL:  RIDEWATCH_ADMIN_TOKEN=$(openssl rand -hex 24) docker compose -f docker/compose.yaml up
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: ridewatch
      POSTGRES_PASSWORD: ridewatch
      POSTGRES_DB: ridewatch
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "ridewatch"]
      interval: 5s
      retries: 10

  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    depends_on:
      db:
        condition: service_healthy
    environment:
      RIDEWATCH_DATABASE_URL: postgresql+psycopg://ridewatch:ridewatch@db/ridewatch
      RIDEWATCH_ADMIN_TOKEN: ${RIDEWATCH_ADMIN_TOKEN:?set an admin token of 24+ characters}
      RIDEWATCH_WORKERS: "2"
      RIDEWATCH_WORKER_IN_PROCESS: "false"  # analysis runs in the worker service below
    ports:
      - "127.0.0.1:8000:8000"

  worker:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["ridewatch", "worker"]
    depends_on:
      db:
        condition: service_healthy
      api:
        condition: service_healthy  # the api container runs `ridewatch db upgrade` first
    restart: on-failure  # a worker refuses a schema behind head and retries
    healthcheck:
      disable: true  # the image's check probes the HTTP port, which a worker does not open
    environment:
      RIDEWATCH_DATABASE_URL: postgresql+psycopg://ridewatch:ridewatch@db/ridewatch
    deploy:
      replicas: 2  # claims keep workers off each other's vehicles; scale with --scale worker=N

volumes:
  pgdata:
