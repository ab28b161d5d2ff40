# attune with PostgreSQL (docker compose up -d, or podman-compose). The database lives on its
# own volume; attune waits for it to be healthy. Build the image first: scripts/package image.
#
# Two attune processes behind one port (they share the database and train each job once,
# docs/deploy.md): docker compose --profile two up -d, with the proxy of docs/deploy.md in front of
# ports 8080 and 8081.
#
# Backups: docker compose exec -T db pg_dump -U attune -Fc attune > attune-$(date +%F).dump
# Restore: docker compose exec -T db pg_restore -U attune -d attune --clean < attune-DATE.dump
# A researcher token: docker compose exec attune attune researcher-token --create --label "lab"

services:
  db:
    image: docker.io/library/postgres:15
    environment:
      POSTGRES_USER: attune
      POSTGRES_DB: attune
      # Set it in a .env file beside this one: ATTUNE_DB_PASSWORD=...
      POSTGRES_PASSWORD: ${ATTUNE_DB_PASSWORD:?set ATTUNE_DB_PASSWORD in .env}
    volumes:
      - db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U attune -d attune"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  attune:
    image: localhost/attune:latest
    depends_on:
      db:
        condition: service_healthy
    environment:
      DATABASE_URL: postgres://attune:${ATTUNE_DB_PASSWORD}@db:5432/attune
      # Behind the reverse proxy of docs/deploy.md:
      ATTUNE_TRUST_FORWARDED_FOR: "true"
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - studies:/etc/attune/studies
    stop_grace_period: 10s
    restart: unless-stopped

  attune-2:
    profiles: ["two"]
    image: localhost/attune:latest
    depends_on:
      db:
        condition: service_healthy
    environment:
      DATABASE_URL: postgres://attune:${ATTUNE_DB_PASSWORD}@db:5432/attune
      ATTUNE_TRUST_FORWARDED_FOR: "true"
    ports:
      - "127.0.0.1:8081:8080"
    volumes:
      - studies:/etc/attune/studies
    stop_grace_period: 10s
    restart: unless-stopped

volumes:
  db:
  studies:
