#!/usr/bin/env bash
# Installs every Debian package jointlab needs to build, test and run, and the npm packages of
# the browser tests (tests/web: playwright-core, @redocly/cli, onnxruntime-web) and of the web UI (web: uPlot),
# each pinned by its package-lock.json.
# Idempotent: asks apt-get only for what is missing. Run as root or with sudo.
# --with-pytorch also installs Debian's python3-torch, for the side-by-side speed comparison
# (bench/pytorch/compare.sh); nothing else needs it.
set -euo pipefail

with_pytorch=0
for arg in "$@"; do
  case "$arg" in
    --with-pytorch) with_pytorch=1 ;;
    *) echo "setup: unknown argument '$arg' (known: --with-pytorch)" >&2; exit 2 ;;
  esac
done

packages=(
  build-essential cmake ninja-build pkg-config git curl ca-certificates
  libeigen3-dev coinor-libipopt-dev liblapack-dev libblas-dev liblbfgspp-dev
  libcpp-httplib-dev nlohmann-json3-dev libsqlite3-dev sqlite3
  libosmesa6-dev libfreetype-dev libpng-dev fonts-dejavu-core
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  chromium prometheus python3-junitparser
  clang libclang-rt-14-dev
  postgresql-15 libpq-dev
  libonnx-dev libprotobuf-dev python3-onnx
  libmatio-dev
  python3-venv
  octave
)
# The browser tests drive Debian's chromium with playwright-core (never a downloaded browser);
# promtool (package prometheus) checks GET /metrics; python3-junitparser reads the JUnit reports;
# clang with its libFuzzer runtime (libclang-rt-14-dev) builds the fuzz targets (scripts/fuzz.sh).
# libpq-dev links the PostgreSQL store; the tests run a throw-away postgresql-15 cluster
# (tests/support/pg_cluster.sh; the package's own cluster is not used).
# libonnx-dev and libprotobuf-dev write the ONNX exports (deploy/); python3-onnx's checker and
# onnxruntime-web (npm, tests/web) check them in the tests.
# libmatio-dev reads MATLAB (MAT 4, 5 and 7.3) dataset uploads (matfile/) and writes the tests' files.
# python3-venv: the Python client (clients/python) installs into a venv offline; its tests do so.
# octave: the MATLAB/Octave client's tests (clients/matlab) run in GNU Octave against the server.
# Ipopt's pkg-config link line names -llapack and -lblas, whose .so links only the -dev packages
# give (coinor-libipopt-dev does not pull them in).
# Node.js and npm: a machine's own (>= 18.17) is kept; Debian 12's (18.20) is installed when missing.
# The npm packages are pinned to versions that run on both (playwright-core 1.61, @redocly/cli 1.34).
if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  packages+=(nodejs npm)
fi
if [ "$with_pytorch" -eq 1 ]; then packages+=(python3-torch); fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present"
else
  echo "setup: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# npm packages, exactly as locked, again only when a lock file changed: the browser tests
# (tests/web) and the web UI's charting library (web: uPlot, served by jointlab serve).
root="$(cd "$(dirname "$0")/.." && pwd)"
for dir in "$root/tests/web" "$root/web"; do
  stamp="$dir/node_modules/.jointlab-lock.sha256"
  want="$(sha256sum "$dir/package-lock.json" | cut -d' ' -f1)"
  rel="${dir#"$root"/}"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "setup: npm ci in $rel"
    PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --prefix "$dir" --no-audit --no-fund --loglevel=error
    echo "$want" > "$stamp"
  else
    echo "setup: npm packages of $rel present"
  fi
done
