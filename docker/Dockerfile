# syntax=docker/dockerfile:1
# COWALK server image: the Python environment is built from the committed uv lock in a build stage and
# copied into a slim runtime. The web dashboard's build stage joins here when web/ exists (issue 6).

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
HEALTHCHECK --interval=30s --timeout=5s CMD ["python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/docs', timeout=4)"]
CMD ["cowalk", "serve", "--host", "0.0.0.0", "--port", "8000"]
