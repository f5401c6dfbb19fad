#!/usr/bin/env bash
# The test command (README, `.ci/run`): sets up the independent test clients on first use,
# then runs `cargo test --release` (extra arguments are passed on to it).
#
# - Python: a venv under target/hil-venv made from hil/requirements.txt (cantools, python-can,
#   py-dempster-shafer, pyserial, crccheck); remade when requirements.txt changes. Its bin/
#   goes first on PATH, so every test that runs `python3` gets the clients.
# - can-utils (`log2asc`): installed with apt-get when missing and apt-get can run as root.
set -euo pipefail
cd "$(dirname "$0")"

venv=target/hil-venv
stamp="$venv/.requirements"
if [ ! -x "$venv/bin/python3" ] || ! cmp -s hil/requirements.txt "$stamp"; then
    echo "test.sh: making the Python venv $venv from hil/requirements.txt" >&2
    rm -rf "$venv"
    mkdir -p target
    if ! python3 -m venv "$venv" 2>/dev/null; then
        # Debian splits venv out of python3; install it when we can.
        if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
            DEBIAN_FRONTEND=noninteractive apt-get update -qq
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3 python3-venv >/dev/null
            rm -rf "$venv"
            python3 -m venv "$venv"
        else
            echo "test.sh: python3 -m venv failed; install python3 and python3-venv" >&2
            exit 1
        fi
    fi
    "$venv/bin/python3" -m pip install -q -r hil/requirements.txt
    cp hil/requirements.txt "$stamp"
fi
export PATH="$PWD/$venv/bin:$PATH"

if ! command -v log2asc >/dev/null; then
    if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
        echo "test.sh: installing can-utils (log2asc) with apt-get" >&2
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq can-utils >/dev/null
    else
        echo "test.sh: log2asc (can-utils) is missing and apt-get cannot run: tests/can_candump.rs will fail" >&2
    fi
fi

exec cargo test --release "$@"
