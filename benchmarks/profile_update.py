"""Where one compiled update's time goes: XLA's CPU profile of ``enoto bench``'s workload, split
into matrix multiplies, elementwise work and data movement, with each part's FLOP rate against
this machine's measured matmul peak.

    python benchmarks/profile_update.py [--algo cql-n] [--compute-dtype float32] [--updates 3]

The profile is the XLA runtime's own trace (``jax.profiler``): one event per executed thunk. A
thunk is a matmul when it is a dot or a library fusion around one (YNNPACK, XNNPACK, oneDNN),
data movement when it is a copy, transpose, concatenate, slice or pad, and elementwise work
otherwise (loop fusions, reductions, random bits). Matmul FLOPs are counted from the compiled
HLO (2 × output size × contracted size per dot). The peak is the best of the batched products
an ensemble layer runs, timed in the same process at the same thread count.
"""

import argparse
import collections
import glob
import json
import math
import re
import tempfile
import time

import jax
import jax.numpy as jnp

from enoto import bench
from enoto.agents import learner as learners

MOVEMENT = (
    "copy",
    "transpose",
    "concatenate",
    "slice",
    "dynamic-slice",
    "dynamic_slice",
    "pad",
    "bitcast",
    "dynamic-update-slice",
    "dynamic_update_slice",
    "gather",
    "scatter",
)
MATMUL = ("dot", "ynn_fusion", "xnn_fusion", "onednn", "__onednn", "custom-call")


def category(thunk: str) -> str:
    name = thunk.split(".")[0]
    if name.startswith(MATMUL):
        return "matmul"
    if name.startswith(MOVEMENT):
        return "data movement"
    return "elementwise"


def dot_flops(hlo: str) -> dict[str, float]:
    """FLOPs of the dots each top-level thunk runs, from the compiled module's text: the dots of
    the computations it calls, transitively, or its own FLOPs when it is a dot itself."""
    shapes, calls, own, entry_dots = {}, collections.defaultdict(list), collections.defaultdict(float), {}
    comp = entry = None
    define = re.compile(r"^\s*(?:ROOT )?%([\w.\-]+) = \w+\[([\d,]*)\]")
    for line in hlo.splitlines():
        head = re.match(r"^(ENTRY )?%([\w.\-]+) ", line)
        if head and line.rstrip().endswith("{"):
            comp = head.group(2)
            entry = comp if head.group(1) else entry
            for name, dims in re.findall(r"([\w.\-]+): \w+\[([\d,]*)\]", line):
                shapes[name] = [int(d) for d in dims.split(",") if d]
        m = define.match(line)
        if not m:
            continue
        name, out = m.group(1), [int(d) for d in m.group(2).split(",") if d]
        shapes[name] = out
        calls[comp] += [(name, callee) for callee in re.findall(r"(?:calls|to_apply)=%([\w.\-]+)", line)]
        if " dot(" in line:
            lhs = re.search(r"dot\(%([\w.\-]+)", line).group(1)
            contracting = [
                int(d) for d in re.search(r"lhs_contracting_dims=\{([\d,]*)\}", line).group(1).split(",") if d
            ]
            lhs_shape = shapes.get(lhs, [1] * (max(contracting) + 1))
            flops = 2.0 * math.prod(out) * math.prod(lhs_shape[d] for d in contracting)
            own[comp] += flops
            if comp == entry:
                entry_dots[name] = flops

    def total(computation: str) -> float:
        return own[computation] + sum(total(callee) for _, callee in calls[computation])

    return {**{instr: total(callee) for instr, callee in calls[entry]}, **entry_dots}


def matmul_peak(dtype) -> float:
    """GFLOP/s of the fastest (N, B, H) x (N, H, H) layout an ensemble layer uses, B = 7,936."""
    n, b, h = 10, 7936, 256
    key = jax.random.PRNGKey(0)
    best = 0.0
    for spec, sa, sb in (("nbi,nio->nbo", (n, b, h), (n, h, h)), ("nob,nib->noi", (n, h, b), (n, h, b))):
        x, w = jax.random.normal(key, sa).astype(dtype), jax.random.normal(key, sb).astype(dtype)
        f = jax.jit(lambda x, w, spec=spec: jnp.einsum(spec, x, w, preferred_element_type=jnp.float32))
        f(x, w).block_until_ready()
        start = time.perf_counter()
        for _ in range(10):
            r = f(x, w)
        r.block_until_ready()
        best = max(best, 2 * n * b * h * h / 1e9 / ((time.perf_counter() - start) / 10))
    return best


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="cql-n")
    p.add_argument("--num-critics", type=int, default=10)
    p.add_argument("--hidden-dims", type=int, nargs="+", default=[256, 256, 256])
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--compute-dtype", default="float32", choices=["float32", "bfloat16"])
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--top", type=int, default=12, help="list the slowest thunks")
    a = p.parse_args()
    config = bench.bench_config(a.algo, a.num_critics, a.batch_size, a.hidden_dims, a.compute_dtype)
    learner = learners.learner_for(config)
    state = learner.create(jax.random.PRNGKey(0), 17, 6, config)
    batch = {k: jnp.asarray(v) for k, v in bench.synthetic_data(a.batch_size, 17, 6).items()}
    update = jax.jit(learner.update, static_argnames="config")
    compiled = update.lower(state, batch, jax.random.PRNGKey(0), config=config).compile()
    flops_of = dot_flops(compiled.as_text())
    state = jax.block_until_ready(update(state, batch, jax.random.PRNGKey(0), config=config)[0])
    folder = tempfile.mkdtemp()
    jax.profiler.start_trace(folder)
    start = time.perf_counter()
    for i in range(a.updates):
        state = update(state, batch, jax.random.PRNGKey(i + 1), config=config)[0]
    jax.block_until_ready(state)
    wall = (time.perf_counter() - start) / a.updates
    jax.profiler.stop_trace()
    profile = jax.profiler.ProfileData.from_file(glob.glob(folder + "/**/*.xplane.pb", recursive=True)[0])
    busy, thunks = collections.Counter(), collections.Counter()
    for plane in profile.planes:
        for line in plane.lines:
            if line.name == "python":
                continue
            for event in line.events:
                if event.name.startswith("ThunkExecutor"):
                    continue
                busy[category(event.name)] += event.duration_ns / 1e6 / a.updates
                thunks[event.name] += event.duration_ns / 1e6 / a.updates
    matmul_flops = sum(flops_of.values())
    total = sum(busy.values())
    peak = matmul_peak(jnp.bfloat16 if a.compute_dtype == "bfloat16" else jnp.float32)
    rows = []
    for cat in ("matmul", "elementwise", "data movement"):
        rate = matmul_flops / 1e9 / (busy[cat] / 1e3) if cat == "matmul" and busy[cat] else None
        rows.append(
            {
                "part": cat,
                "ms_per_update": round(busy[cat], 1),
                "share": round(busy[cat] / total, 3),
                "gflop_per_sec": None if rate is None else round(rate, 1),
            }
        )
    print("| part | ms per update (thread-summed) | share | GFLOP/s |\n|---|---|---|---|")
    for r in rows:
        print(f"| {r['part']} | {r['ms_per_update']} | {100 * r['share']:.1f} % | {r['gflop_per_sec'] or '—'} |")
    print("\nslowest thunks (ms per update, GFLOP of their dots):")
    for name, ms in thunks.most_common(a.top):
        print(f"  {name:40s} {ms:8.1f}  {flops_of.get(name, 0.0) / 1e9:6.2f}")
    print(
        json.dumps(
            {
                "algo": a.algo,
                "compute_dtype": a.compute_dtype,
                "wall_ms_per_update": round(1e3 * wall, 1),
                "matmul_gflop_per_update": round(matmul_flops / 1e9, 2),
                "gflop_per_sec_wall": round(matmul_flops / 1e9 / wall, 1),
                "measured_matmul_peak_gflop_per_sec": round(peak, 1),
                "parts": rows,
                "devices": str(jax.devices()),
                "jax": jax.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
