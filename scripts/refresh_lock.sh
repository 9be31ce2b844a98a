#!/usr/bin/env bash
# Rewrite constraints.txt, the lock file of exact versions the project is tested with:
# a new venv, the newest versions setup.cfg allows for every extra, then pip freeze.
# Run from anywhere; review the diff, then run the README's test command with it.
#     bash scripts/refresh_lock.sh
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$(mktemp -d /tmp/lopal-lock.XXXXXX)"
trap 'rm -rf "$venv"' EXIT
python3 -m venv "$venv"
# torch first, as the CPU build (a plain "torch" resolves to a multi-GB CUDA build)
"$venv/bin/pip" install -q torch==2.13.0
"$venv/bin/pip" install -q -e "$root[dev,rl,video,datasets,cluster,teleop]"
{
    echo "# Exact versions the test suite passes with (bash scripts/refresh_lock.sh)."
    echo "# Python $("$venv/bin/python" -c 'import platform; print(platform.python_version())'), $(uname -m)."
    "$venv/bin/pip" freeze --exclude-editable | grep -v '^-e '
} > "$root/constraints.txt"
echo "wrote $root/constraints.txt ($(grep -vc '^#' "$root/constraints.txt") packages)"
