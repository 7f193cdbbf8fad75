"""What a conditional body of a CUDA graph may hold, on this GPU and driver (a probe for the
device loop's rebuild, ``Launches._loop_rebuild``): each case captures a ``wp.capture_while``
of 3 iterations whose body runs one operation under ``wp.capture_if``, launches the graph and
checks the result against the same operation run plainly.

    python benchmarks/gpu_capture_probe.py          (on a CUDA device; prints one line a case)
"""

import sys

import numpy as np
import warp as wp


@wp.kernel
def count_down(ctl: wp.array(dtype=wp.int32)):
    """ctl[0]: the while condition, ctl[1]: iterations left, ctl[2]: the if condition."""
    left = ctl[1] - 1
    ctl[1] = left
    ctl[2] = 1
    if left <= 0:
        ctl[0] = 0


@wp.kernel
def refill(src: wp.array(dtype=wp.int32), keys: wp.array(dtype=wp.int32), vals: wp.array(dtype=wp.int32)):
    i = wp.tid()
    keys[i] = src[i]
    vals[i] = i


@wp.kernel
def add_one(a: wp.array(dtype=wp.int32)):
    a[wp.tid()] += 1


def run_case(name, dev, body, check):
    n_iter = 3
    ctl = wp.array([1, n_iter, 0], dtype=wp.int32, device=dev)

    def loop_body():
        wp.launch(count_down, dim=1, inputs=[ctl], device=dev)
        wp.capture_if(ctl[2:3], on_true=body)

    print(f"--- {name}", file=sys.stderr, flush=True)
    try:
        with wp.ScopedCapture(device=dev) as cap:
            wp.capture_while(ctl[0:1], loop_body)
        ctl.assign(np.array([1, n_iter, 0], dtype=np.int32))
        wp.capture_launch(cap.graph)
        wp.synchronize_device(dev)
        ok, what = check(n_iter)
        print(f"{name}: captured and ran; {'right' if ok else 'WRONG'} ({what})", flush=True)
    except Exception as e:  # noqa: BLE001
        print(f"{name}: FAILED {type(e).__name__}: {e}", flush=True)
        wp.synchronize_device(dev)


def main():
    wp.init()
    dev = wp.get_device(sys.argv[1] if len(sys.argv) > 1 else "cuda:0")
    print(wp.__version__, dev.name, flush=True)
    n = 10_000
    rng = np.random.default_rng(1)
    src_np = rng.integers(0, 1 << 20, n).astype(np.int32)
    src = wp.array(src_np, dtype=wp.int32, device=dev)
    keys = wp.zeros(2 * n, dtype=wp.int32, device=dev)
    vals = wp.zeros(2 * n, dtype=wp.int32, device=dev)
    a = wp.zeros(n, dtype=wp.int32, device=dev)
    wp.utils.radix_sort_pairs(keys, vals, n)  # the sort's temp buffer exists before any capture
    sorted_np = np.sort(src_np, kind="stable")

    run_case("kernel", dev, lambda: wp.launch(add_one, dim=n, inputs=[a], device=dev),
             lambda k: (bool((a.numpy() == k).all()), f"a = {a.numpy()[:2]}"))

    def sort_body():
        wp.launch(refill, dim=n, inputs=[src, keys, vals], device=dev)
        wp.utils.radix_sort_pairs(keys, vals, n)

    def sort_check(_):
        k = keys.numpy()[:n]
        return bool((k == sorted_np).all() and (src_np[vals.numpy()[:n]] == k).all()), "keys sorted"

    run_case("radix_sort_pairs", dev, sort_body, sort_check)
    a.zero_()
    run_case("memset (zero_)", dev, lambda: (a.zero_(), wp.launch(add_one, dim=n, inputs=[a], device=dev)),
             lambda k: (bool((a.numpy() == 1).all()), "a = 1"))
    pinned = wp.array(np.full(n, 7, np.int32), dtype=wp.int32, device="cpu", pinned=dev.is_cuda)
    run_case("copy from pinned host", dev, lambda: wp.copy(a, pinned),
             lambda k: (bool((a.numpy() == 7).all()), "a = 7"))
    scan_out = wp.zeros(n, dtype=wp.int32, device=dev)
    wp.utils.array_scan(a, scan_out, inclusive=False)
    run_case("array_scan", dev, lambda: wp.utils.array_scan(a, scan_out, inclusive=False),
             lambda k: (bool((scan_out.numpy() == np.concatenate([[0], np.cumsum(a.numpy())[:-1]])).all()), "scan"))
    pts = wp.array(rng.random((n, 3)).astype(np.float32), dtype=wp.vec3, device=dev)
    grid = wp.HashGrid(32, 32, 32, device=dev)
    grid.build(pts, 0.05)
    run_case("HashGrid.build", dev, lambda: grid.build(pts, 0.05), lambda k: (True, "built"))
    # after all captures, a plain sort must still work (a driver or cub error left behind?)
    print("--- plain sort after the captures", file=sys.stderr, flush=True)
    sort_body()
    wp.synchronize_device(dev)
    print(f"plain sort after the captures: {'right' if sort_check(0)[0] else 'WRONG'}", flush=True)


if __name__ == "__main__":
    main()
