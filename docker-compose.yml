# Production-like stack: PostgreSQL, the backend behind a TLS-terminating proxy (Caddy), and a
# gateway with simulated actuators.
#   EMA_GATEWAY_KEY=$(docker compose run --rm backend ema keys create --role gateway) docker compose up
# (the key is created in the database the backend uses; keys are never baked into images).
# Clients reach https://$EMA_SITE (443); the backend's plain HTTP stays on the compose network.
# A real certificate: put cert.pem and key.pem in ./certs and set EMA_TLS="/certs/cert.pem /certs/key.pem".
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: ema
      POSTGRES_PASSWORD: ${EMA_DB_PASSWORD:-ema}
      POSTGRES_DB: ema
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U ema -d ema"]
      interval: 5s
      timeout: 5s
      retries: 20

  backend:
    build: .
    command: ["ema", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    environment:
      EMA_DATABASE_URL: postgresql://ema:${EMA_DB_PASSWORD:-ema}@postgres:5432/ema
      EMA_PUBLIC_READ: ${EMA_PUBLIC_READ:-0}
      EMA_ANALYSIS_WORKERS: ${EMA_ANALYSIS_WORKERS:-1}  # per server process
      EMA_RETENTION_DAYS: ${EMA_RETENTION_DAYS:-365}
      FORWARDED_ALLOW_IPS: "*"  # only the proxy reaches it: take the client address from it
    expose:
      - "8000"  # not published: clients come through the proxy, over TLS
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 5s
      retries: 12

  proxy:
    image: caddy:2
    ports:
      - "443:443"
      - "80:80"  # redirects to https
    environment:
      SITE_ADDRESS: ${EMA_SITE:-localhost}
      TLS_MODE: ${EMA_TLS:-internal}
    volumes:
      - ./deploy/Caddyfile:/etc/caddy/Caddyfile:ro
      - ./certs:/certs:ro
      - caddy:/data
    depends_on:
      backend:
        condition: service_healthy

  gateway:
    build: .
    command: ["ema", "gateway", "--simulate", "12", "--backend", "http://backend:8000", "--spool", "/spool"]
    environment:
      EMA_API_KEY: ${EMA_GATEWAY_KEY:?create a gateway key first, see the comment at the top}
      RERUN_ANALYTICS: "0"
    volumes:
      - spool:/spool
    depends_on:
      backend:
        condition: service_healthy

volumes:
  pgdata:
  spool:
  caddy:
