# The vehicle, a Zenoh router and a capture service writing run directories to a volume.
#   docker compose -f docker/compose.yaml up --build
# QGroundControl on the host gets the vehicle on UDP 14550 as it would from PX4 SITL.
# Runs land in the volume "runs" (docker compose -f docker/compose.yaml cp capture:/runs .).
# Ports are published on 127.0.0.1 only: anyone who can send the vehicle a datagram can fly it
# unless MAVLink signing is required. To open them to other machines, give the vehicle a key
# (mount it and replace --insecure with --signing-key /run/secrets/key, see
# docs/guides/signing.md) and drop the "127.0.0.1:" in front of the ports.
name: morphquad

services:
  router:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: morphquad:latest
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "127.0.0.1:7447:7447/tcp"    # tools on this machine join the bus here

  sitl:
    image: morphquad:latest
    depends_on: [router, capture]   # it resolves "capture" (its API link) when it starts
    # the realistic world (sitl's default: sensors, the EKF, wind); "--world", "paper" for the
    # paper's. --insecure: inside the container it binds every interface; the ports below decide
    command: ["sitl", "--bind", "0.0.0.0", "--insecure",
              "--gcs", "host.docker.internal:14550",
              "--api", "capture:14540",
              "--zenoh-listen", "tcp/0.0.0.0:7448",
              "--zenoh-connect", "tcp/router:7447"]
    extra_hosts:
      - "host.docker.internal:host-gateway"
    ports:
      - "127.0.0.1:18570:18570/udp"  # the vehicle's ground-station port (PX4's)
      - "127.0.0.1:14580:14580/udp"  # the vehicle's API port (PX4's)

  capture:
    image: morphquad:latest
    depends_on: [router]
    entrypoint: ["sh", "-c", "exec morphquad capture --out /runs/capture-$$(date +%Y%m%d-%H%M%S) --sysid 1 --mavlink udpin:0.0.0.0:14540 --zenoh-mode client --zenoh-connect tcp/router:7447 --schema-timeout 120"]
    volumes:
      - runs:/runs

volumes:
  runs:
