"""The heavy kernels' CUDA launch shapes (``kernels/launch_shape.py``): chosen by size, carried
to the kernels, overridable for benchmarks with a checked environment variable.  Their physics
on a GPU (capped and uncapped kernels give the same run bit for bit) is in tests/test_cuda.py."""

import dataclasses

import pytest

from helpers import scene
from warpmill.engine import Simulation
from warpmill.gpu_defaults import GPU_CAPPED_MIN_BALLS, gpu_engine_defaults, gpu_register_caps
from warpmill.kernels import launch_shape
from warpmill.kernels.ball_ball import make_row_pass
from warpmill.kernels.features import Features
from warpmill.kernels.step import make_step_kernel


def test_register_caps_default_by_size_and_from_the_environment(monkeypatch):
    """A GPU batch runs the capped kernels from GPU_CAPPED_MIN_BALLS balls up, not below; the
    environment's choice wins on both sides."""
    assert not gpu_register_caps(1, {}) and not gpu_register_caps(GPU_CAPPED_MIN_BALLS - 1, {})
    assert gpu_register_caps(GPU_CAPPED_MIN_BALLS, {}) and gpu_register_caps(10**6, {})
    monkeypatch.setenv("WARPMILL_GPU_ENGINE", "register_caps=0")
    assert not gpu_register_caps(10**6, gpu_engine_defaults())
    monkeypatch.setenv("WARPMILL_GPU_ENGINE", "register_caps=1")
    assert gpu_register_caps(10, gpu_engine_defaults())
    monkeypatch.setenv("WARPMILL_GPU_ENGINE", "register_caps=yes")
    with pytest.raises(ValueError, match="register_caps = 'yes'; allowed: 0, 1"):
        gpu_engine_defaults()


def test_the_cpu_ignores_register_caps():
    """A CPU launch has no register file: asked for or not, the CPU builds its one kernel set."""
    s = scene("2d")
    assert not Simulation(s, register_caps=True).features.register_caps
    assert Simulation(s, register_caps=True).features == Simulation(s).features


def test_capped_features_reach_the_kernels(monkeypatch):
    """Features.register_caps gives the step and row-pass kernels their register caps, and no
    caps without it."""
    monkeypatch.delenv("WARPMILL_CUDA_KERNELS", raising=False)
    feat = Features(dim=2, row_lanes=4)
    capped = dataclasses.replace(feat, register_caps=True)
    for make, name in ((make_step_kernel, "step"), (make_row_pass, "rows")):
        assert launch_shape.REGISTER_CAPS[name] > 0
        assert make(capped).options.get("cuda_max_registers") == launch_shape.REGISTER_CAPS[name]
        assert "cuda_max_registers" not in make(feat).options
    assert "capped" in capped.label() and "capped" not in feat.label()


def test_register_caps_from_the_environment(monkeypatch):
    """WARPMILL_CUDA_KERNELS replaces a kernel's cap, capped or not; a bad entry is refused
    with the variable, the kernel and the allowed range named."""
    monkeypatch.setenv("WARPMILL_CUDA_KERNELS", "step=96, rows=0")
    assert launch_shape.cap_of("step") == launch_shape.cap_of("step", True) == 96
    assert launch_shape.cap_of("rows", True) == 0
    assert launch_shape.cap_of("build", True) == launch_shape.REGISTER_CAPS["build"]
    assert launch_shape.kernel_options("rows", True) == {"module": "unique"}
    for bad, msg in (("walls=128", "kernel 'walls': allowed step, rows, build, liner, bulk"),
                     ("rows=300", r"rows register cap = 300: allowed 0 \(none\) or \[24, 255\]"),
                     ("step=8", "step register cap = 8"),
                     ("step=128:64", "expected name=REGISTERS")):
        monkeypatch.setenv("WARPMILL_CUDA_KERNELS", bad)
        with pytest.raises(ValueError, match=f"WARPMILL_CUDA_KERNELS: .*{msg}"):
            launch_shape.cap_of("step")


def test_launch_blocks_from_the_environment(monkeypatch):
    """WARPMILL_CUDA_BLOCKS sets the threads a block of a step's launches on a GPU (none by
    default: Warp's 256); a bad entry names the variable, the launch and the allowed values."""
    monkeypatch.delenv(launch_shape.BLOCK_ENV, raising=False)
    assert launch_shape.launch_blocks() == {}
    monkeypatch.setenv(launch_shape.BLOCK_ENV, "rows=128, step=64")
    assert launch_shape.launch_blocks() == {"rows": 128, "step": 64}
    for bad, msg in (("walls=128", "launch 'walls': allowed rows, pairs, liner, step"),
                     ("rows=100", r"rows threads a block = 100: allowed a multiple of 32 in \[32, 1024\]"),
                     ("step=2048", "step threads a block = 2048"),
                     ("step=0", "step threads a block = 0"),
                     ("rows:128", "expected name=THREADS")):
        monkeypatch.setenv(launch_shape.BLOCK_ENV, bad)
        with pytest.raises(ValueError, match=f"{launch_shape.BLOCK_ENV}: .*{msg}"):
            launch_shape.launch_blocks()
    assert Simulation(scene("2d")).launch_blocks == {}  # the CPU's launches have no blocks


def test_the_cpu_ignores_the_lane_sum():
    """The lanes' warp-shuffle sum is a GPU's: on the CPU, asked for or not, the row pass writes
    its 4 parts (the lane-sum kernel is never built there)."""
    s = scene("slab")
    sim = Simulation(s, pair_list="lanes", lane_sum=True)
    assert not sim.features.lane_sum and sim.features.sum_parts == sim.features.row_lanes == 4
    assert sim.sums.force.shape == (4, sim.model.n_balls)
    assert sim.features == Simulation(s, pair_list="lanes").features


def test_lane_sum_parts_and_traffic():
    """With the lane sum the row pass leaves one part of the PairSums, not L, and the step's
    modelled traffic loses the other parts' writes and reads (3 vec3 a part, each way)."""
    feat = Features(dim=3, row_lanes=4)
    summed = dataclasses.replace(feat, lane_sum=True)
    assert (feat.sum_parts, summed.sum_parts) == (4, 1)
    assert Features(dim=3, half_list=True).sum_parts == 2 and Features(dim=3).sum_parts == 0
    assert "lane-sum" in summed.label() and "lane-sum" not in feat.label()
    sim = Simulation(scene("slab"), pair_list="lanes")
    before = sim.step_traffic_bytes()
    sim.features = dataclasses.replace(sim.features, lane_sum=True)  # the model's arithmetic only
    assert before - sim.step_traffic_bytes() == 3 * 2 * 3 * 12  # 3 parts less, written and read


def test_lane_sum_default_without_events_and_from_the_environment(monkeypatch):
    """A GPU's lanes add up through shuffles by default where no collision events are logged
    (with events the shuffled row pass measured 3x slower), not with them; the environment's
    choice wins on both sides; a bad value is refused."""
    from warpmill.gpu_defaults import gpu_lane_sum

    assert gpu_lane_sum({}, events=False) and not gpu_lane_sum({}, events=True)
    monkeypatch.setenv("WARPMILL_GPU_ENGINE", "lane_sum=0")
    assert not gpu_lane_sum(gpu_engine_defaults(), events=False)
    monkeypatch.setenv("WARPMILL_GPU_ENGINE", "lane_sum=1")
    assert gpu_lane_sum(gpu_engine_defaults(), events=True)
    monkeypatch.setenv("WARPMILL_GPU_ENGINE", "lane_sum=on")
    with pytest.raises(ValueError, match="lane_sum = 'on'; allowed: 0, 1"):
        gpu_engine_defaults()


def test_capped_blocks_are_whole_rows_of_warps():
    """The capped launches' threads a block pass the environment's own check (whole warps, so a
    row's 4 lanes share one)."""
    text = ",".join(f"{k}={v}" for k, v in launch_shape.CAPPED_BLOCKS.items())
    assert launch_shape.launch_blocks(text) == launch_shape.CAPPED_BLOCKS


def _ptx(kernel, tmp_path) -> str:
    """The kernel's CUDA module as PTX for sm_90, from Warp's bundled NVRTC (no GPU or driver)."""
    import warp as wp

    from warpmill.device import init_warp

    init_warp()
    runtime = wp._src.context.runtime
    if not (getattr(runtime, "is_cuda_enabled", False) and 90 in (getattr(runtime, "nvrtc_supported_archs", None) or ())):
        pytest.skip("this Warp build has no NVRTC for sm_90")
    paths = wp.compile_aot_module(kernel.module, arch=90, module_dir=str(tmp_path / kernel.key), use_ptx=True)
    return "\n".join(open(p).read() for p in paths)


def test_cuda_modules_compile_without_a_gpu(tmp_path):
    """The GPU-only code compiles for CUDA here, where no test can run it: the lane sum's warp
    shuffles (a native CUDA snippet the CPU never builds) are in its row pass and not in the
    4-part one; the caps reach the PTX as .maxnreg; the liner pass and the step after it build."""
    from warpmill.kernels.step import make_liner_pass

    base = Features(dim=2, row_lanes=4, register_caps=True)
    summed = _ptx(make_row_pass(dataclasses.replace(base, lane_sum=True)), tmp_path)
    assert summed.count("shfl.sync") >= 27  # 9 floats from each of 3 other lanes
    assert ".maxnreg 64" in summed
    assert "shfl.sync" not in _ptx(make_row_pass(base), tmp_path)
    split = Features(dim=2, liner_pass=True, register_caps=True)
    assert f".maxnreg {launch_shape.REGISTER_CAPS['bulk']}" in _ptx(make_step_kernel(split), tmp_path)
    assert f".maxnreg {launch_shape.REGISTER_CAPS['liner']}" in _ptx(make_liner_pass(split), tmp_path)
