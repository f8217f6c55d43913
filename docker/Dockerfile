# One image for every process of the stack: mhg-router, mhg-vehicle-sim, mhg-mocap, mhg-gateway, mhg-cli.
# Built by `make compose-demo` (docker/compose-demo.sh) from a wheelhouse made on the host, because a
# container here has no package index: docker build --network host --build-arg BASE_IMAGE=... -f docker/Dockerfile .
# BASE_IMAGE: any Debian-like image with Python >= 3.11 and its venv module; the official slim image by default.
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE}

# The wheelhouse holds the project's wheel and every runtime dependency (pip wheel on the host).
COPY docker/wheelhouse /tmp/wheelhouse
RUN python3 -m venv /opt/mhg \
    && /opt/mhg/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheelhouse mpc-hil-gateway \
    && rm -rf /tmp/wheelhouse \
    && NUMBA_CACHE_DIR=/opt/mhg/numba-cache /opt/mhg/bin/python -c "import vehicle_sim.physics_kernels, gateway.control.law_kernel, gateway.attitude_filter, gateway.held_motion, gateway.kalman_rows, gateway.gate_rows" \
    && chmod -R a+rwX /opt/mhg/numba-cache \
    && useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin mhg \
    && mkdir -p /var/log/mhg \
    && chown mhg /var/log/mhg

# The compiled kernels (vehicle_sim physics, the MPC tick, the attitude filter), compiled above as
# root, load from here for any user (numba probes that it may write there, even to load; each
# container writes only its own copy).
ENV PATH=/opt/mhg/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/opt/mhg/numba-cache
USER 10001
WORKDIR /var/log/mhg

# The gateway's own check; compose gives each service the check that fits it.
HEALTHCHECK --interval=5s --timeout=5s --start-period=20s --retries=3 \
    CMD ["mhg-cli", "health", "--config", "/etc/mhg/gateway.toml"]
CMD ["mhg-gateway", "--config", "/etc/mhg/gateway.toml", "--log-dir", "/var/log/mhg"]
