# ridewatch service image: `ridewatch serve` under uvicorn as a non-root user.
# Build from the repository root:  docker build -f docker/Dockerfile -t ridewatch .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /srv/ridewatch

COPY pyproject.toml README.md constraints.txt ./
COPY app ./app
COPY model ./model
COPY detectors ./detectors
COPY migrations ./migrations
COPY alembic.ini ./
RUN pip install -c constraints.txt . && useradd --create-home --uid 10001 ridewatch \
    && mkdir -p /var/lib/ridewatch && chown ridewatch /var/lib/ridewatch

USER ridewatch
# SQLite by default (a volume); production sets RIDEWATCH_DATABASE_URL to PostgreSQL.
ENV RIDEWATCH_DATABASE_URL=sqlite:////var/lib/ridewatch/ridewatch.db
VOLUME /var/lib/ridewatch
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=3s CMD python -c \
    "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"
# Migrate, then serve (the service refuses to start on a schema behind head). More than one
# worker (RIDEWATCH_WORKERS) needs RIDEWATCH_SESSION_SECRET, shared by them.
CMD ["sh", "-c", "ridewatch db upgrade && exec ridewatch serve --host 0.0.0.0 --port 8000 --workers ${RIDEWATCH_WORKERS:-1}"]
