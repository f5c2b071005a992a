#!/usr/bin/env sh
# Regenerates environment.txt, the course's exact lock (every package ==, transitive ones included), from
# pyproject.toml's ranges with the runtime dependencies and the extras [lab] and [test], for Python 3.11 on
# Linux x86_64 (course servers, Docker, Binder, Colab). Needs uv (pip install uv). Run from the clone's root:
#     sh tools/lock-environment.sh
# torch is held at 2.13.0 and resolved from the CPU build (torch-2.13.0+cpu, whose dependencies carry no
# CUDA libraries); the lock then names it torch==2.13.0, which any index satisfies: the CPU index's
# 2.13.0+cpu where it is given (pip prefers the +cpu build, a higher version), or PyPI's CUDA build
# (see docs/install.md). TORCH_CPU_WHEELS=<folder> resolves torch from a local folder holding that wheel
# instead of https://download.pytorch.org/whl/cpu.
set -eu
cd "$(dirname "$0")/.."
if [ -n "${TORCH_CPU_WHEELS:-}" ]; then
  torch_source="--find-links $TORCH_CPU_WHEELS"
else
  torch_source="--extra-index-url https://download.pytorch.org/whl/cpu --index-strategy unsafe-best-match"
fi
# shellcheck disable=SC2086  # torch_source is two or three words on purpose
printf -- '-e .[lab,test]\ntorch==2.13.0\n' \
  | uv pip compile - --python-version 3.11 --python-platform x86_64-manylinux_2_28 $torch_source \
      --custom-compile-command "sh tools/lock-environment.sh" --quiet \
  | sed 's/^torch==2\.13\.0+cpu$/torch==2.13.0/' > environment.txt.tmp
mv environment.txt.tmp environment.txt
