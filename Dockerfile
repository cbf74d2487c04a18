# One image for the backend and the gateway: the locked Python dependencies, the project, and the
# dashboard built into frontend/dist (served by `ema serve` at /).
FROM node:20-bookworm-slim AS frontend
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci
COPY frontend/ ./
RUN npm run build

FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 RERUN_ANALYTICS=0 NUMBA_CACHE_DIR=/app/.numba-cache
WORKDIR /app
COPY requirements.lock ./
RUN pip install --no-cache-dir --require-hashes -r requirements.lock
COPY pyproject.toml README.md ./
COPY contract/ contract/
COPY actuator/ actuator/
COPY backend/ backend/
COPY db/ db/
COPY ema/ ema/
COPY gateway/ gateway/
COPY live_view/ live_view/
COPY --from=frontend /src/frontend/dist frontend/dist
RUN pip install --no-cache-dir --no-deps -e .
# The estimators' numba kernels, compiled into the image: a container's first analysis does not wait.
RUN python -c "from actuator.identification.compile import compile_kernels; compile_kernels()"
RUN useradd --create-home ema && mkdir -p /data /spool && chown ema /data /spool && chown -R ema /app/.numba-cache
USER ema
EXPOSE 8000
CMD ["ema", "serve", "--host", "0.0.0.0", "--port", "8000"]
