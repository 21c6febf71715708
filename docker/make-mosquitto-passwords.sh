#!/bin/sh
# Writes docker/secrets/mosquitto-passwords for compose.yaml from the passwords in
# docker/secrets/{gcs,operator,viewer}.password (one line each; create them first, mode 600).
# Uses the mosquitto image's own mosquitto_passwd, so nothing needs installing on the host.
set -eu
cd "$(dirname "$0")/secrets"
: > mosquitto-passwords
for user in gcs operator viewer; do
  docker run --rm -v "$PWD:/s" eclipse-mosquitto:2 \
    mosquitto_passwd -b /s/mosquitto-passwords "$user" "$(cat "$user.password")"
done
chmod 600 mosquitto-passwords
