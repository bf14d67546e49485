# morphquad: the SITL vehicle (default), or any other morphquad command.
#   docker build -f docker/Dockerfile -t morphquad .
#   docker run --rm --add-host=host.docker.internal:host-gateway \
#       -p 127.0.0.1:18570:18570/udp -p 127.0.0.1:7447:7447/tcp morphquad
# Ports: the vehicle listens on 18570/udp (ground-station link) and 14580/udp (API link),
# PX4's local ports, and Zenoh on 7447/tcp; it sends telemetry to 14550/udp and 14540/udp
# (of the host here), where it does not listen. Inside the container it binds every interface
# (--insecure): the published ports decide who reaches it, and -p 127.0.0.1:... keeps that to
# this machine. To open them to other machines, require signing instead: mount a key and
# replace --insecure with --signing-key /path/to/key (docs/guides/signing.md).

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
# Compile the numerical kernels into numba's cache now, so that the vehicle starts at once:
# both worlds, as the vehicle's default is the realistic one (sensors, EKF, rotor chain, wind)
# and its kernels are not the paper world's.
RUN morphquad sim circle --no-figures --out /tmp/warm-up \
    && morphquad sim circle --world realistic --no-figures --out /tmp/warm-up-realistic \
    && rm -rf /tmp/warm-up /tmp/warm-up-realistic
EXPOSE 18570/udp 14580/udp 7447/tcp
ENTRYPOINT ["morphquad"]
CMD ["sitl", "--bind", "0.0.0.0", "--insecure", "--gcs", "host.docker.internal:14550", \
     "--zenoh-listen", "tcp/0.0.0.0:7447"]
