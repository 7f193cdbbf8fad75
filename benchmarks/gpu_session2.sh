#!/usr/bin/env bash
# One device call in the last of gpu_carry.sh's calls: CUDA tests, the quick study,
# the per-batch profile of the full study, and the GPU bench's size and batch groups.
#   bash benchmarks/gpu_session2.sh TESTS_S QUICK_S PROFILE_S BENCH_S
R=$PWD
bash benchmarks/gpu_session.sh "tests:${1:-80}" "quickstudy:${2:-150}" > "$OUT/session.log" 2>&1
grep -v "^\s*$" "$OUT/session.log" | tail -14
source benchmarks/gpu_setup.sh >/dev/null 2>&1
cd /tmp/site || exit 1
timeout "${3:-90}" python3 "$R/benchmarks/gpu_profile.py" --steps 1500 > "$OUT/profile.log" 2>&1
grep "^('" "$OUT/profile.log"; grep "^sweep of" "$OUT/profile.log"
timeout "${4:-170}" python3 -c "import sys; from warpmill.cli import main; sys.exit(main(sys.argv[1:]))" \
  bench --device cuda:0 --big --groups sizes batch --json "$OUT/bench_gpu.json" --plot "$OUT/bench_gpu.png" \
  > "$OUT/bench_gpu.log" 2>&1
echo "bench rc $?"; grep -v "^  (settled" "$OUT/bench_gpu.log" | tail -25
