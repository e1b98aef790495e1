#!/usr/bin/env bash
# The scale table on one GPU in one go (issue 16), in under 10 minutes:
#   1. the per-step profile (benchmarks/pair_profile.py) at M = 64, 128, 256: all pairs,
#      the neighbour list, and the neighbour list with per-drone blocks (about 3 minutes
#      with compilation);
#   2. TSympOCNet (default presets) on room_swap M = 64, 128, 256 and the 3-D swarm
#      (benchmarks/scale.py --device gpu), each in its own process under LIMIT seconds
#      (+ 15 s slack), printing the same table as on the CPU.
# A run past its limit is reported as killed: re-run it with a larger LIMIT.
# Needs JAX with CUDA (pip install "jax[cuda12]") and the project installed.
#
# Usage: bash benchmarks/gpu_scale.sh [--quick]
#   --quick: the profile at M = 64 and room_swap M = 64 only (a smoke run, about 2 minutes)
# Environment: PYTHON (default python), LIMIT (seconds per run, default 90),
#   NEIGHBOURS (k of the runs' neighbour list; default the presets': 8 from 64 drones),
#   SEED (default 0).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python}
LIMIT=${LIMIT:-90}
SEED=${SEED:-0}
SIZES=64,128,256
SCENARIOS=room_swap_64,room_swap_128,room_swap_256,swarm3d
if [[ "${1:-}" == "--quick" ]]; then
  SIZES=64
  SCENARIOS=room_swap_64
  LIMIT=${LIMIT_QUICK:-60}
elif [[ -n "${1:-}" ]]; then
  echo "usage: bash benchmarks/gpu_scale.sh [--quick]" >&2
  exit 2
fi
EXTRA=()
if [[ -n "${NEIGHBOURS:-}" ]]; then
  EXTRA=(--neighbours "$NEIGHBOURS")
fi
"$PYTHON" -c "import jax; print('JAX', jax.__version__, jax.devices('gpu'))"
"$PYTHON" benchmarks/pair_profile.py --device gpu --sizes "$SIZES" --repeats 3 \
  --out benchmarks/results/pair_profile_gpu.json
"$PYTHON" benchmarks/scale.py --device gpu --methods tsympocnet --scenarios "$SCENARIOS" \
  --seeds "$SEED" --time-limit "$LIMIT" --slack 15 --out benchmarks/results/scale_gpu.json \
  "${EXTRA[@]}"
