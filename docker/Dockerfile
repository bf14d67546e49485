# morphquad: the SITL vehicle (default), or any other morphquad command.
#   docker build -f docker/Dockerfile -t morphquad .
#   docker run --rm --add-host=host.docker.internal:host-gateway morphquad
# Ports: MAVLink 14550/udp (ground station) and 14540/udp (API) are where the vehicle sends
# telemetry; it listens on 18570/udp and 14580/udp (PX4's local ports); Zenoh on 7447/tcp.

FROM python:3.11-slim AS build
WORKDIR /opt/morphquad
COPY pyproject.toml README.md ./
COPY autopilot autopilot
COPY sitl sitl
COPY gcs_scripts gcs_scripts
# The README's install command (tests/test_docker.py keeps the two the same).
RUN python3 -m venv .venv && .venv/bin/pip install --no-cache-dir .

FROM python:3.11-slim
# /runs is where the compose file's capture service writes (a volume takes its owner).
RUN useradd --create-home --uid 1000 morphquad && mkdir /runs && chown 1000:1000 /runs
COPY --from=build /opt/morphquad/.venv /opt/morphquad/.venv
ENV PATH=/opt/morphquad/.venv/bin:$PATH \
    PYTHONUNBUFFERED=1
USER 1000:1000
WORKDIR /home/morphquad
# Compile the numerical kernels into numba's cache now, so that the vehicle starts at once.
RUN morphquad sim circle --no-figures --out /tmp/warm-up && rm -rf /tmp/warm-up
EXPOSE 14550/udp 14540/udp 18570/udp 14580/udp 7447/tcp
ENTRYPOINT ["morphquad"]
CMD ["sitl", "--bind", "0.0.0.0", "--gcs", "host.docker.internal:14550", \
     "--zenoh-listen", "tcp/0.0.0.0:7447"]
