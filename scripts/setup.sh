#!/usr/bin/env bash
# Installs every Debian package jointlab needs to build, test and run.
# Idempotent: asks apt-get only for what is missing. Run as root or with sudo.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git curl ca-certificates
  libeigen3-dev coinor-libipopt-dev liblbfgspp-dev
  libcpp-httplib-dev nlohmann-json3-dev libsqlite3-dev sqlite3
  libosmesa6-dev libfreetype-dev libpng-dev fonts-dejavu-core
  libgtest-dev libgmock-dev googletest libbenchmark-dev
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present"
  exit 0
fi

echo "setup: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
