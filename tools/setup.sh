#!/usr/bin/env bash
# Installs what `make test` and `make demo` need on a fresh Debian machine, and nothing twice.
# System packages come from apt; the Rust toolchain (cargo, rustfmt, clippy) is the machine's.
# libopencv-dev, clang and libclang-dev are for the opencv feature (the `opencv` crate builds
# its bindings with libclang against Debian's OpenCV 4.6). The ONNX Runtime
# shared library (loaded at run time by `ort`, feature onnx) is taken from the PyPI onnxruntime
# wheel into .deps/onnxruntime/; the detector finds it there unless ORT_DYLIB_PATH says otherwise.
set -euo pipefail

APT_PACKAGES=(pkg-config libopencv-dev clang libclang-dev)
# Extra packages, if a caller needs more.
read -r -a EXTRA <<<"${EXTRA_APT_PACKAGES:-}"
APT_PACKAGES+=("${EXTRA[@]}")

missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if ((${#missing[@]})); then
    echo "setup: installing ${missing[*]} with apt-get"
    if [ "$(id -u)" -ne 0 ]; then
        if ! command -v sudo >/dev/null 2>&1; then
            echo "setup: need root (or sudo) to install ${missing[*]} with apt-get" >&2
            exit 1
        fi
        SUDO=sudo
    else
        SUDO=
    fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

for tool in cargo rustfmt cargo-clippy; do
    if ! command -v "$tool" >/dev/null 2>&1; then
        echo "setup: $tool not found; install the Rust toolchain (rustup) with the rustfmt and clippy components" >&2
        exit 1
    fi
done
ORT_VERSION=1.31.1
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ORT_DIR="$ROOT/.deps/onnxruntime"
ORT_LIB="$ORT_DIR/libonnxruntime.so.$ORT_VERSION"
if [ ! -f "$ORT_LIB" ]; then
    PYTHON="$(command -v python3 || true)"
    if [ -z "$PYTHON" ]; then
        echo "setup: python3 (with pip) is needed to fetch the onnxruntime $ORT_VERSION wheel" >&2
        exit 1
    fi
    echo "setup: fetching ONNX Runtime $ORT_VERSION (PyPI wheel onnxruntime==$ORT_VERSION) into $ORT_DIR"
    WHEELS="$ROOT/.deps/wheels"
    mkdir -p "$WHEELS" "$ORT_DIR"
    "$PYTHON" -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
        --dest "$WHEELS" "onnxruntime==$ORT_VERSION"
    "$PYTHON" - "$WHEELS" "$ORT_VERSION" "$ORT_LIB" <<'PY'
import glob, shutil, sys, zipfile
wheels, version, out = sys.argv[1:]
found = sorted(glob.glob(f"{wheels}/onnxruntime-{version}-*.whl"))
if not found:
    sys.exit(f"setup: no onnxruntime-{version} wheel in {wheels}")
member = f"onnxruntime/capi/libonnxruntime.so.{version}"
with zipfile.ZipFile(found[-1]) as z, z.open(member) as src, open(out + ".part", "wb") as dst:
    shutil.copyfileobj(src, dst)
shutil.move(out + ".part", out)
PY
fi
echo "setup: ok (ONNX Runtime: $ORT_LIB)"
