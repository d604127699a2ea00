# The dry run in a container: `docker build -f deploy/Dockerfile -t aaal .` from the repository,
# then `docker run --rm aaal` flies `aaal dry-run` against the stub vehicles (everything on the
# container's loopback). On a companion computer the same image runs the flight with the host's
# network and the serial/USB devices passed in (docs/companion.md).
FROM python:3.11-slim-bookworm

# OpenCV's headless wheel needs libgomp at run time; nothing else comes from the system.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /src
COPY pyproject.toml README.md ./
COPY aaal_flight ./aaal_flight
COPY mocap ./mocap
COPY safety ./safety
COPY sim_stub ./sim_stub
COPY scenarios ./scenarios
COPY configs ./configs
COPY config ./config
# the package links aaal_flight/_data/* to the folders above: the wheel gets copies
RUN pip install --no-cache-dir '.[plots]' && rm -rf /src

WORKDIR /flight
# logs go here: mount a volume to keep them (-v $PWD/logs:/flight/logs)
CMD ["aaal", "dry-run"]
