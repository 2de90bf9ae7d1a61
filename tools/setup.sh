#!/usr/bin/env bash
# Installs what `make test` and `make demo` need on a fresh Debian machine, and nothing twice.
# System packages come from apt; the Rust toolchain (cargo, rustfmt, clippy) is the machine's.
# `make bench` adds libopencv-dev clang libclang-dev (the opencv feature). Later issues add the
# ONNX Runtime library from the PyPI onnxruntime wheel into .deps/ (onnx feature).
set -euo pipefail

APT_PACKAGES=(pkg-config)
# Extra packages a target asks for (make bench: OpenCV for the comparison rows).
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
echo "setup: ok"
