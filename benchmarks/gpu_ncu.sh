#!/usr/bin/env bash
# The last device call of gpu_carry.sh's parts: the charges of gpu_ncu.py, then Nsight Compute on
# the step's kernels of each case (text reports into $OUT).  bash benchmarks/gpu_ncu.sh [CASES...]
R=$PWD
source benchmarks/gpu_setup.sh >/dev/null 2>&1
cp "$R"/benchmarks/gpu_ncu.py "$R"/benchmarks/gpu_order.py "$R"/benchmarks/gpu_steady.py /tmp/site/
cd /tmp/site
cases=${*:-2d 3d}
ncu --version | tail -1
for c in $cases; do
  [ -f /tmp/ncu_charges/$c.npz ] || timeout 300 python3 gpu_ncu.py make $c 2>&1 | tee -a "$OUT/make.log"
done
kernels=${NCU_KERNELS:-step|rows}  # e.g. NCU_KERNELS='step|rows|build_list_grid' NCU_SKIP=0 NCU_COUNT=4
for c in $cases; do
  timeout 240 ncu --clock-control none -k "regex:$kernels" --launch-skip "${NCU_SKIP:-6}" --launch-count "${NCU_COUNT:-2}" --set full \
    python3 gpu_ncu.py launch $c > "$OUT/ncu_$c.txt" 2>&1
  echo "$c: ncu rc $?"; grep -E "Duration|Registers Per|Achieved Occupancy|Memory Throughput|DRAM Throughput|Theoretical Occupancy|Block Limit Registers" "$OUT/ncu_$c.txt" | head -30
done
