# One image for every role of a fleet, the router included; the role is the command (see
# docker-compose.yml, made by `flexmlfd compose`; its secrets by `flexmlfd credentials`).
# The build stage installs the pinned dependencies (constraints.txt, as `make` does) and the project
# into a venv and prunes it; the image is the base with that venv, a user and the entrypoint, nothing
# else (no binutils, no pip, no sources, no build folder, no egg-info).

# the dependencies' list, from pyproject.toml: the build stage copies only this list, so an edit of
# pyproject.toml that leaves the dependencies as they were (an entry point, a tool's setting) keeps the
# cached layer that installs them (the legacy builder and BuildKit both compare a copied file's content)
FROM python:3.11-slim AS deps
COPY pyproject.toml /
RUN python3 -c "import tomllib; print('\n'.join(tomllib.load(open('/pyproject.toml', 'rb'))['project']['dependencies']))" > /deps.txt

FROM python:3.11-slim AS build
# strip: pybullet's wheel ships its 134 MB extension with debug information (9 MB without)
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends binutils \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY constraints.txt ./
COPY --from=deps /deps.txt ./
# the dependencies first, in a layer of their own (an edit of the code does not install them again),
# without what no role uses: pybullet's sample data, gym envs, examples and EGL renderer (the worlds are
# built from primitive shapes, in DIRECT mode), the libraries' own test suites, and debug information
RUN python3 -m venv /opt/flexmlfd \
    && /opt/flexmlfd/bin/pip install --no-cache-dir -q -c constraints.txt -r deps.txt setuptools \
    && cd /opt/flexmlfd/lib/python3.11/site-packages \
    && rm -rf pybullet_data pybullet_envs pybullet_examples pybullet_robots eglRenderer*.so \
    && find . -depth -type d -name tests -exec rm -rf {} + \
    && find . -name '*.so' -exec sh -c 'for f; do if readelf -S "$f" | grep -q "\.debug_info"; then strip --strip-debug "$f"; fi; done' sh {} +
COPY pyproject.toml README.md ./
COPY fleet fleet
COPY lci lci
COPY policy_service policy_service
COPY sim sim
RUN /opt/flexmlfd/bin/pip install --no-cache-dir -q --no-deps --no-build-isolation . \
    && /opt/flexmlfd/bin/pip uninstall -q -y setuptools pip \
    && /opt/flexmlfd/bin/python -c "import pybullet, sklearn, scipy.spatial, zenoh, fleet.cli, lci, policy_service, sim"

FROM python:3.11-slim
# the user every role runs as (fleet/deploy/entrypoint.sh drops to it); the runs volume is its folder
RUN echo 'flexmlfd:x:10001:10001:flexmlfd:/runs:/usr/sbin/nologin' >> /etc/passwd \
    && echo 'flexmlfd:x:10001:' >> /etc/group \
    && mkdir -p /runs && chown 10001:10001 /runs
COPY --from=build /opt/flexmlfd /opt/flexmlfd
COPY fleet/deploy/entrypoint.sh /usr/local/bin/flexmlfd-entrypoint
ENV PATH=/opt/flexmlfd/bin:$PATH OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONUNBUFFERED=1
WORKDIR /runs
# 7447: the router (Zenoh, TCP); 8080: the teacher's web page (gui)
EXPOSE 7447 8080
ENTRYPOINT ["flexmlfd-entrypoint"]
