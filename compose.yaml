# attune with PostgreSQL (docker compose up -d, or podman-compose). The database lives on its
# own volume; attune waits for it to be healthy and for its migrations. Build the image first:
# scripts/package image.
#
# Two database roles (docs/deploy.md, "A database role with only what the server needs"). The
# owner, attune, owns the tables: the one-shot `migrate` service applies the migrations as it and
# gives attune_server what the server does to each table and nothing else (making the role, with
# its password, on the first run). The attune services connect as attune_server, which cannot
# create, alter, drop or empty a table, nor change, delete or truncate an audit line, nor drop the
# audit log's triggers. An upgrade is `docker compose up -d` with the new image: migrate runs
# before the servers start. (A compose that starts a service before the one it depends on has
# completed, as older podman-compose does, starts attune too early: it exits, saying the schema
# is not migrated, and its restart policy brings it back once it is.)
#
# In a .env file beside this one, two different passwords (letters and digits: they go into
# URLs), e.g. from `openssl rand -hex 24`: ATTUNE_DB_PASSWORD, the owner's, and
# ATTUNE_SERVER_DB_PASSWORD, the server's.
#
# Two attune processes behind one port (they share the database and train each job once,
# docs/deploy.md): docker compose --profile two up -d, with the proxy of docs/deploy.md in front of
# ports 8080 and 8081.
#
# Backups, as the owner: docker compose exec -T db pg_dump -U attune -Fc attune > attune-$(date +%F).dump
# Restore, then grant again: docker compose exec -T db pg_restore -U attune -d attune --clean < attune-DATE.dump
#   && docker compose run --rm migrate
# The server's key (what makes the stored join keys and resume codes open nothing) is made on the
# `key` volume at the first start; keep a copy apart from the database's backups:
#   docker compose exec attune cat /var/lib/attune/attune.key
# A researcher token (as attune_server, which may add tokens and audit lines):
#   docker compose exec attune attune researcher-token --create-db --label "lab"

services:
  db:
    image: docker.io/library/postgres:15
    environment:
      # The owner of the database and its tables; only migrate, backups and restores log in as it.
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

  # Applies the migrations as the owner, gives attune_server exactly what the server needs
  # (making it with ATTUNE_SERVER_DB_PASSWORD if it is missing, setting its password to it if it
  # is there), and exits.
  migrate:
    image: localhost/attune:latest
    command: ["migrate", "--grant", "attune_server"]
    depends_on:
      db:
        condition: service_healthy
    environment:
      DATABASE_URL: postgres://attune:${ATTUNE_DB_PASSWORD}@db:5432/attune
      ATTUNE_SERVER_DB_PASSWORD: ${ATTUNE_SERVER_DB_PASSWORD:?set ATTUNE_SERVER_DB_PASSWORD in .env}
    restart: "no"

  attune:
    image: localhost/attune:latest
    depends_on:
      db:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully
    environment:
      DATABASE_URL: postgres://attune_server:${ATTUNE_SERVER_DB_PASSWORD}@db:5432/attune
      # The server's key, made here at the first start, the same for both processes.
      ATTUNE_KEY_FILE: /var/lib/attune/attune.key
      # Behind the reverse proxy of docs/deploy.md:
      ATTUNE_TRUST_FORWARDED_FOR: "true"
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - studies:/etc/attune/studies
      - key:/var/lib/attune
    stop_grace_period: 10s
    restart: unless-stopped

  attune-2:
    profiles: ["two"]
    image: localhost/attune:latest
    depends_on:
      migrate:
        condition: service_completed_successfully
      # started once the first has made the key
      attune:
        condition: service_healthy
    environment:
      DATABASE_URL: postgres://attune_server:${ATTUNE_SERVER_DB_PASSWORD}@db:5432/attune
      ATTUNE_KEY_FILE: /var/lib/attune/attune.key
      ATTUNE_TRUST_FORWARDED_FOR: "true"
    ports:
      - "127.0.0.1:8081:8080"
    volumes:
      - studies:/etc/attune/studies
      - key:/var/lib/attune
    stop_grace_period: 10s
    restart: unless-stopped

volumes:
  db:
  studies:
  key:
