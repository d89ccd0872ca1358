#!/usr/bin/env bash
# Installs every Debian 12 package that FiMa-Reader's build, tests and benchmarks need.
# Idempotent: packages already present are left alone; nothing is fetched from outside Debian.
# Usage: packaging/install-deps.sh [--check]   (--check lists what is missing and exits 1 if any)
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build pkg-config git clang-format clang-tidy
  # the stack
  libboost1.81-all-dev
  libopencv-dev libopencv-contrib-dev
  libzxing-dev
  libeigen3-dev
  libmodbus-dev
  libsqlite3-dev sqlite3
  libssl-dev              # the web UI's password hashes (PBKDF2), session tokens (CSPRNG), SHA-256
  zlib1g-dev
  libcairo2-dev
  libfec-dev              # Reed-Solomon with erasures (the joint Data Matrix read)
  libcli11-dev
  libspdlog-dev libfmt-dev
  nlohmann-json3-dev
  libgpiod-dev
  libsystemd-dev          # sd_notify: the service's readiness and watchdog pings (server/supervision)
  libmosquitto-dev        # the MQTT publisher's client library (server/fleet: Sparkplug B and JSON)
  libprotobuf-dev protobuf-compiler  # the Sparkplug B payloads: protoc generates them from server/fleet/sparkplug_b.proto
  # tests and benchmarks
  googletest libgtest-dev libgmock-dev
  clang libclang-rt-14-dev  # make fuzz: clang's libFuzzer and its sanitizer runtimes (tests/fuzz)
  valgrind                # the valgrind.* tests: writes inside OpenCV, ZXing, libmodbus, protobuf (tests/fuzz)
  libbenchmark-dev
  poppler-utils           # pdftoppm: tests rasterise the generated PDFs
  fonts-dejavu-core       # the PDF captions' font
  # real clients of the end-to-end tests (tests/e2e), run by Debian's /usr/bin/python3;
  # pymodbus 3.0 imports serial_asyncio even for TCP (only a Recommends of its package)
  python3 mbpoll python3-pymodbus python3-serial-asyncio
  # the MQTT tests (tests/e2e/mqtt_e2e.py, fima_sparkplug_publisher_tests): Debian's broker started on a
  # loopback port, its clients, and a Sparkplug B decoder in Python (protoc --python_out at test time)
  mosquitto mosquitto-clients python3-protobuf
  # the web UI's browser test (tests/e2e/web): Debian's chromium, driven by playwright-core from npm
  chromium nodejs
  # GET /metrics' test (tests/e2e/metrics_e2e.py): promtool check metrics, and a Prometheus the
  # test starts itself on a loopback port (the package's own service is not used: in a container its
  # postinst is denied starting it, which leaves the install done)
  prometheus
  # the Debian package and its tests (make package, ctest -L packaging): cpack's dpkg-shlibdeps,
  # the man page from --help, lintian, systemd-analyze and systemd-sysusers, deb-systemd-helper,
  # userdel, and man and groff to render the page
  dpkg-dev help2man lintian systemd init-system-helpers passwd man-db groff-base
  # peers measured against in tests and benchmarks
  libapriltag-dev
  libdmtx-dev
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
# Debian's nodejs comes without npm (a package of its own); a nodejs that bundles npm needs none.
if ! command -v npm >/dev/null 2>&1; then missing+=(npm); fi

if [ "${1:-}" = "--check" ]; then
  if [ ${#missing[@]} -gt 0 ]; then
    echo "missing: ${missing[*]}"
    exit 1
  fi
  echo "all ${#PACKAGES[@]} packages installed"
  exit 0
fi

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages already installed"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
