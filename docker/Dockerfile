# syntax=docker/dockerfile:1
# COWALK server image: the dashboard is built from the committed npm lock in a Node stage, the Python
# environment from the committed uv lock in a build stage; both are copied into a slim runtime, where the
# server serves the dashboard from /app/web/dist (its default web_dir).

FROM node:20-bookworm-slim AS web
WORKDIR /web
COPY web/package.json web/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY web/index.html web/tsconfig.json web/vite.config.ts ./
COPY web/src ./src
RUN npm run build

FROM python:3.11-slim-bookworm AS build
ENV UV_LINK_MODE=copy UV_COMPILE_BYTECODE=1 UV_PYTHON_DOWNLOADS=never
RUN pip install --no-cache-dir "uv==0.13.8"
WORKDIR /app
COPY pyproject.toml uv.lock README.md ./
RUN uv sync --locked --no-dev --no-install-project
COPY cowalk ./cowalk
COPY cowalk_cli ./cowalk_cli
COPY device_bridge ./device_bridge
COPY orthosis_sim ./orthosis_sim
COPY server ./server
RUN uv sync --locked --no-dev
COPY --from=web /web/dist ./web/dist

FROM python:3.11-slim-bookworm AS runtime
RUN groupadd --system --gid 10001 cowalk \
    && useradd --system --uid 10001 --gid 10001 --home-dir /app cowalk \
    && mkdir -p /data && chown 10001:10001 /data
WORKDIR /app
COPY --from=build --chown=10001:10001 /app /app
ENV PATH="/app/.venv/bin:${PATH}" COWALK_DATA_DIR=/data PYTHONUNBUFFERED=1
USER 10001:10001
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s CMD ["python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/', timeout=4)"]
CMD ["cowalk", "serve", "--host", "0.0.0.0", "--port", "8000"]
