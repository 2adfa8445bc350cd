# quadsil: one image for the three programs (simplant, autopilot, gs) and the zenoh router.
#
#   docker build -f docker/Dockerfile -t quadsil .        (from the repository root)
#   docker run --rm quadsil simplant --help
#
# The install steps are the Makefile's venv recipe (the README's set-up) without the test
# extra: a venv in /opt/quadsil/.venv and an editable install of the tree copied beside it, so
# packaged names (`--scenario hover`) resolve exactly as in a clone. tests/unit/test_docker.py
# runs these RUN lines outside Docker; a RUN line it does not know fails that test.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    MAVLINK20=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    VIRTUAL_ENV=/opt/quadsil/.venv \
    PATH=/opt/quadsil/.venv/bin:$PATH

# The unprivileged user every program runs as; /data is its working folder (gs record output).
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin quadsil \
 && mkdir -p /data /etc/quadsil \
 && chown quadsil:quadsil /data

WORKDIR /opt/quadsil
COPY pyproject.toml README.md ./
COPY quadsil ./quadsil
COPY simplant ./simplant
COPY autopilot ./autopilot
COPY groundstation ./groundstation
COPY scenarios ./scenarios
COPY docker/healthcheck.py docker/zenoh_router.py docker/zenoh-router.json5 docker/zenoh-client.json5 ./docker/

# The Makefile's venv recipe: python -m venv, upgrade pip, install the project (editable).
RUN python -m venv .venv \
 && .venv/bin/python -m pip install --quiet --upgrade pip \
 && .venv/bin/python -m pip install --quiet -e .

# Default configs where the compose file mounts its own (same content, so `docker run` works).
COPY docker/zenoh-router.json5 docker/zenoh-client.json5 docker/autopilot.toml /etc/quadsil/

USER quadsil
WORKDIR /data

# Healthy = the ports named in QUADSIL_HEALTH (e.g. "udp:4560 tcp:7447") are bound in this
# container's network namespace; without it, the installed programs import.
HEALTHCHECK --interval=5s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "/opt/quadsil/docker/healthcheck.py"]

# No ENTRYPOINT: the command is the program (simplant, autopilot, gs, or the router script).
CMD ["gs", "--help"]
