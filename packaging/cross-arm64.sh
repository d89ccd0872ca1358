#!/usr/bin/env bash
# The arm64 package of FiMa-Reader for the appliance board, cross-built on an amd64 Debian 12
# machine, with the unit tests run under qemu-user-static (correctness only: emulated timing says
# nothing about the board). `make package-arm64` runs it. Heavy; not part of `make test` or CI.
#
# Why a chroot: Debian 12's :arm64 -dev packages of the stack (OpenCV's above all) cannot all be
# installed beside the amd64 ones the normal build uses, and installing them would change the
# build machine. So the script debootstraps an amd64 Debian 12 chroot (build-arm64/chroot), adds
# the arm64 architecture there, installs crossbuild-essential-arm64, the :arm64 -dev packages and
# qemu-user-static, and builds there with packaging/cross/aarch64-linux-gnu.cmake. No binfmt_misc
# is needed: CMake runs arm64 programs through the emulator (CMAKE_CROSSCOMPILING_EMULATOR).
#
# Usage: packaging/cross-arm64.sh [--jobs N] [--no-tests] [--tests REGEX] [--setup-only] [--work DIR]
#   --tests REGEX only the unit tests whose ctest names match (all of them take hours under qemu)
#   --setup-only  make the chroot and install its packages, then stop
#   --work DIR  where the chroot and the build go (default: build-arm64 in the clone)
# Needs root (debootstrap, chroot, mount) and Debian's mirror. Writes
# DIR/packages/fima-reader_<version>_arm64.deb (and the client packages) and DIR/test-results.txt.
# Steps are resumable: a chroot already set up is reused (delete DIR/chroot to start again).
set -euo pipefail

SRC="$(cd "$(dirname "$0")/.." && pwd)"
WORK="$SRC/build-arm64"
JOBS="$(nproc)"
TESTS=1
SETUP_ONLY=0
TEST_REGEX=.
MIRROR="${FIMA_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
while [ $# -gt 0 ]; do
  case "$1" in
    --jobs) JOBS="${2:?--jobs needs a number}"; shift 2 ;;
    --no-tests) TESTS=0; shift ;;
    --setup-only) SETUP_ONLY=1; shift ;;
    --tests) TEST_REGEX="${2:?--tests needs a regular expression}"; shift 2 ;;
    --work) WORK="${2:?--work needs a folder}"; shift 2 ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    *) echo "cross-arm64: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$JOBS" in ''|*[!0-9]*) echo "cross-arm64: --jobs wants a number, not '$JOBS'" >&2; exit 2 ;; esac
if [ "$(id -u)" -ne 0 ]; then echo "cross-arm64: run as root (debootstrap, chroot)" >&2; exit 1; fi
if [ "$(dpkg --print-architecture)" != amd64 ]; then echo "cross-arm64: the build machine must be amd64" >&2; exit 1; fi

CHROOT="$WORK/chroot"
mkdir -p "$WORK"
log() { echo "cross-arm64: $(date +%T) $*"; }
step_start=$(date +%s)
elapsed() { echo "$(( $(date +%s) - step_start )) s"; }

# The :arm64 -dev packages: install-deps.sh's libraries (the stack and the test peers), by name.
# Header-only and architecture-independent packages come without :arm64.
ARM64_DEV=(
  libboost1.81-dev libopencv-dev libopencv-contrib-dev libzxing-dev libmodbus-dev libsqlite3-dev
  libssl-dev zlib1g-dev libcairo2-dev libfec-dev libspdlog-dev libfmt-dev libgpiod-dev libsystemd-dev
  libgtest-dev libgmock-dev libapriltag-dev libdmtx-dev libmosquitto-dev libprotobuf-dev
)
ALL_ARCH=(libeigen3-dev libcli11-dev nlohmann-json3-dev googletest)
# Build-machine programs of the build and of the tests (pdftoppm and the PDF font: tests/app).
HOST_TOOLS=(crossbuild-essential-arm64 cmake pkg-config qemu-user-static help2man dpkg-dev file
            ca-certificates git python3 poppler-utils fonts-dejavu-core
            protobuf-compiler) # protoc runs on the build machine (server/fleet/sparkplug_b.proto)

# 1. The chroot: Debian 12 amd64, minimal.
if [ ! -e "$CHROOT/.fima-chroot-ready" ]; then
  if ! command -v debootstrap >/dev/null 2>&1; then
    log "installing debootstrap on the build machine"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends debootstrap
  fi
  log "debootstrap bookworm into $CHROOT"
  debootstrap --variant=minbase bookworm "$CHROOT" "$MIRROR"
  touch "$CHROOT/.fima-chroot-ready"
  log "chroot made ($(elapsed))"
fi

# /proc and /dev for the chroot's programs, unmounted at exit.
mounts=()
cleanup() { for m in "${mounts[@]}"; do umount -l "$m" 2>/dev/null || true; done; }
trap cleanup EXIT
for m in proc dev dev/pts; do
  if ! mountpoint -q "$CHROOT/$m"; then
    case "$m" in
      proc) mount -t proc proc "$CHROOT/proc" ;;
      *) mount --bind "/$m" "$CHROOT/$m" ;;
    esac
    mounts=("$CHROOT/$m" "${mounts[@]}")
  fi
done
in_chroot() { chroot "$CHROOT" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LC_ALL=C.UTF-8 \
  DEBIAN_FRONTEND=noninteractive "$@"; }

# 2. The arm64 architecture, the cross toolchain and the :arm64 libraries.
# (a chroot made by an older version of this script gets the packages it lacks: apt-get is idempotent)
if [ ! -e "$CHROOT/.fima-packages-ready" ] || [ "$SRC/packaging/cross-arm64.sh" -nt "$CHROOT/.fima-packages-ready" ]; then
  step_start=$(date +%s)
  cp /etc/resolv.conf "$CHROOT/etc/resolv.conf"
  in_chroot dpkg --add-architecture arm64
  in_chroot apt-get update -qq
  in_chroot apt-get install -y -qq --no-install-recommends "${HOST_TOOLS[@]}" "${ALL_ARCH[@]}" \
    "${ARM64_DEV[@]/%/:arm64}"
  touch "$CHROOT/.fima-packages-ready"
  log "packages installed ($(elapsed)); chroot size $(du -shx "$CHROOT" | cut -f1)"
fi
if [ "$SETUP_ONLY" -eq 1 ]; then log "chroot ready: $CHROOT"; exit 0; fi

# 3. The sources as committed (git archive: no build trees, nothing uncommitted), then the build.
step_start=$(date +%s)
rm -rf "$CHROOT/src.new"
mkdir -p "$CHROOT/src.new"
git -C "$SRC" archive --format=tar HEAD | tar -x -C "$CHROOT/src.new"
if [ -d "$CHROOT/src" ]; then
  # Unchanged files keep their time stamps, so that a second run compiles only what changed.
  (cd "$CHROOT/src.new" && find . -type f -print0) | while IFS= read -r -d '' f; do
    if cmp -s "$CHROOT/src.new/$f" "$CHROOT/src/$f"; then touch -r "$CHROOT/src/$f" "$CHROOT/src.new/$f"; fi
  done
fi
rm -rf "$CHROOT/src"
mv "$CHROOT/src.new" "$CHROOT/src"
log "sources of $(git -C "$SRC" rev-parse --short HEAD) copied"
in_chroot cmake -S /src -B /build -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_TOOLCHAIN_FILE=/src/packaging/cross/aarch64-linux-gnu.cmake -DFIMA_BUILD_BENCH=OFF \
  -DCPACK_DEBIAN_PACKAGE_ARCHITECTURE=arm64
in_chroot cmake --build /build -j"$JOBS"
log "built ($(elapsed))"
in_chroot file /build/app/fima

# 4. The unit tests under qemu (the GoogleTest suites; the end-to-end and packaging tests need
# the host's clients and tools, and time, that an emulator does not give).
if [ "$TESTS" -eq 1 ]; then
  step_start=$(date +%s)
  set +e
  in_chroot ctest --test-dir /build -j"$JOBS" --timeout 900 --output-on-failure -E '^(e2e|packaging)\.' -R "$TEST_REGEX" \
    > "$WORK/test-results.txt" 2>&1
  test_rc=$?
  set -e
  tail -n 25 "$WORK/test-results.txt"
  log "unit tests under qemu: exit $test_rc ($(elapsed)); full log $WORK/test-results.txt"
  # (the package is made even when they fail, for a look at it; the exit code says they failed)
fi

# 5. The packages: fima-reader and the client packages (dpkg-shlibdeps resolves the arm64
# libraries' packages).
step_start=$(date +%s)
in_chroot sh -c 'cd /build && DEB_HOST_ARCH=arm64 cpack'
mkdir -p "$WORK/packages"
cp "$CHROOT"/build/packages/*.deb "$WORK/packages/"
log "packages: $(ls "$WORK"/packages/*.deb | tr '\n' ' ') ($(elapsed))"
for deb in "$WORK"/packages/*.deb; do
  dpkg-deb -f "$deb" Package Version Architecture Depends
done
if [ "$TESTS" -eq 1 ] && [ "$test_rc" -ne 0 ]; then
  echo "cross-arm64: the package is built, but unit tests failed under qemu: $WORK/test-results.txt" >&2
  exit 1
fi
