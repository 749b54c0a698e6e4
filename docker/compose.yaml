# The service on PostgreSQL, with a Dask scheduler and worker for batch jobs (CADLOC_DASK_SCHEDULER).
# Replicas of `cadloc` may share the database (robots agree through row locks): put a load balancer in
# front of `docker compose up --scale cadloc=N` with the ports mapping removed.
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_PASSWORD: cadloc
      POSTGRES_DB: cadloc
    volumes: [db:/var/lib/postgresql/data]
  scheduler:
    image: ghcr.io/dask/dask:latest
    command: ["dask", "scheduler"]
  worker:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["dask", "worker", "tcp://scheduler:8786"]
    depends_on: [scheduler]
  cadloc:
    build: {context: .., dockerfile: docker/Dockerfile}
    environment:
      CADLOC_DATABASE_URL: postgresql+psycopg://postgres:cadloc@db:5432/cadloc
      CADLOC_DASK_SCHEDULER: tcp://scheduler:8786
      CADLOC_API_KEYS: ${CADLOC_API_KEYS:?set CADLOC_API_KEYS=write:<sha256 of a key>}
    ports: ["8000:8000"]
    volumes: [data:/data]
    depends_on: [db, scheduler]
volumes:
  db: {}
  data: {}
