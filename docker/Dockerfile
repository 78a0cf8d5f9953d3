# flutterscope: the online service, the built-in simulation, the recorder and the tools,
# in one image. Build from the repository root:
#     docker build -f docker/Dockerfile -t flutterscope .
# The dependencies are the pinned ones of constraints.txt (the same as `make demo`).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1

WORKDIR /opt/flutterscope
COPY pyproject.toml constraints.txt README.md ./
COPY service ./service
COPY adapters ./adapters
COPY schemas ./schemas
RUN pip install -c constraints.txt . \
 && useradd --create-home --uid 1000 flutterscope \
 && mkdir -p /runs && chown flutterscope /runs
COPY docker/zenoh /etc/flutterscope/zenoh

USER flutterscope
WORKDIR /runs
ENTRYPOINT ["flutterscope"]
CMD ["--help"]
