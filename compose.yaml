# Mosquitto, the SITL aircraft and the ground-station daemon together (docs/container.md).
#   docker/make-mosquitto-passwords.sh   (once, after writing docker/secrets/*.password)
#   python -m gcs.signing keygen docker/secrets/signing.key
#   docker compose up --build
name: uav-gcs

services:
  mosquitto:
    image: eclipse-mosquitto:2
    volumes:
      - ./docker/mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
      - ./docker/mosquitto.acl:/mosquitto/config/acl:ro
      - ./docker/secrets/mosquitto-passwords:/mosquitto/config/passwords:ro
    ports:
      - "127.0.0.1:1883:1883"
    restart: unless-stopped

  sitl:
    # The simulation image (Dockerfile target "sim"): the SITL and the flight test.
    build:
      context: .
      target: sim
    image: uav-gcs-companion-sim:latest
    entrypoint: ["sitl"]
    command: ["run", "--scenario", "/opt/uav-gcs/examples/step_response.toml",
              "--mavlink", "udpout:gcs:14550", "--speedup", "1",
              "--signing-key-file", "/run/secrets/signing_key",
              "--report-dir", "/tmp/report"]
    secrets:
      - signing_key

  gcs:
    # The daemon-only image (Dockerfile target "daemon"): no simulator inside.
    build:
      context: .
      target: daemon
    image: uav-gcs-companion:latest
    depends_on:
      - mosquitto
      - sitl
    command: ["run", "--connect", "udpin:0.0.0.0:14550",
              "--mqtt", "mqtt://mosquitto:1883",
              "--signing-key-file", "/run/secrets/signing_key"]
    # On a bench or in the field the vehicle is on a telemetry radio and the camera on its own
    # IP link (docs/hil-bench.md): pass the radio's serial device through, connect to it
    # instead of the SITL, and take the camera from its stream, e.g.
    #   devices:
    #     - /dev/serial/by-id/usb-FTDI_FT231X-if00-port0:/dev/ttyUSB0
    #   group_add:
    #     - dialout
    #   ports:
    #     - "5600:5600/udp"
    #   command: ["run", "--connect", "serial:/dev/ttyUSB0:57600",
    #             "--video", "front=rtp://0.0.0.0:5600", "--video-latency-s", "0.12",
    #             "--mqtt", "mqtt://mosquitto:1883",
    #             "--signing-key-file", "/run/secrets/signing_key"]
    environment:
      GCS_MQTT_USERNAME: gcs
      # The password is read from a file mounted as a secret, never from the command line.
      GCS_MQTT_PASSWORD_FILE: /run/secrets/mqtt_password
    secrets:
      - signing_key
      - mqtt_password
    restart: unless-stopped

secrets:
  signing_key:
    file: ./docker/secrets/signing.key
  mqtt_password:
    file: ./docker/secrets/gcs.password
