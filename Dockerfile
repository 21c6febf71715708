# The ground-station daemon (`gcs`) and the bundled SITL (`sitl`) in one image.
#   docker build -t uav-gcs-companion .
#   docker run --rm uav-gcs-companion run --connect udpin:0.0.0.0:14550 --mqtt mqtt://broker:1883
# compose.yaml runs Mosquitto, the SITL and the daemon together (docs/container.md).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# A fixed, unprivileged user: the daemon needs no root for UDP/TCP above 1024.
RUN groupadd --system --gid 10001 gcs \
 && useradd --system --uid 10001 --gid gcs --home-dir /home/gcs --create-home \
    --shell /usr/sbin/nologin gcs

WORKDIR /opt/uav-gcs
COPY pyproject.toml README.md ./
COPY gcs ./gcs
COPY sitl ./sitl
COPY vision ./vision
COPY guidance ./guidance
COPY examples ./examples
RUN pip install --no-cache-dir . \
 && python -c "import gcs.cli, sitl.cli"

USER gcs:gcs
WORKDIR /home/gcs

# MAVLink from the vehicle (udpin) and nothing else: MQTT is an outgoing connection.
EXPOSE 14550/udp

ENTRYPOINT ["gcs"]
CMD ["--help"]
