# Two images from one file (docs/container.md):
#   docker build -t uav-gcs-companion .                      the daemon alone (gcs, wireformat,
#                                                           vision, guidance; no simulator)
#   docker build --target sim -t uav-gcs-companion-sim .    the SITL and the flight test too
#   docker run --rm uav-gcs-companion run --connect udpin:0.0.0.0:14550 --mqtt mqtt://broker:1883
# compose.yaml runs Mosquitto, the SITL (sim image) and the daemon (daemon image) together.
FROM python:3.11-slim AS base

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# A fixed, unprivileged user: the daemon needs no root for UDP/TCP above 1024.
RUN groupadd --system --gid 10001 gcs \
 && useradd --system --uid 10001 --gid gcs --home-dir /home/gcs --create-home \
    --shell /usr/sbin/nologin gcs

WORKDIR /opt/uav-gcs
# The versions CI passed with (constraints.txt, `make lock`), for the build backend too.
COPY pyproject.toml README.md constraints.txt ./
ENV PIP_CONSTRAINT=/opt/uav-gcs/constraints.txt
COPY gcs ./gcs
COPY wireformat ./wireformat
COPY vision ./vision
COPY guidance ./guidance

# The simulation image: the SITL, the flight-test harness and the example scenarios as well.
FROM base AS sim
COPY sitl ./sitl
COPY flighttest ./flighttest
COPY examples ./examples
RUN pip install --no-cache-dir . \
 && python -c "import gcs.cli, sitl.cli, flighttest.fly"
USER gcs:gcs
WORKDIR /home/gcs
ENTRYPOINT ["sitl"]
CMD ["--help"]

# The daemon-only image (the default target): the build fails if the simulator got in, or if
# the daemon cannot start without it.
FROM base AS daemon
RUN pip install --no-cache-dir . \
 && cd / \
 && python -c "import importlib.util as u; assert u.find_spec('sitl') is None and u.find_spec('flighttest') is None, 'the simulator is in the daemon image'" \
 && ! python -c "import sitl" 2>/dev/null \
 && python -c "import gcs.daemon, gcs.cli" \
 && gcs run --help > /dev/null

USER gcs:gcs
WORKDIR /home/gcs

# MAVLink from the vehicle (udpin) and nothing else: MQTT is an outgoing connection.
EXPOSE 14550/udp

ENTRYPOINT ["gcs"]
CMD ["--help"]
