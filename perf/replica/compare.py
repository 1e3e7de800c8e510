"""Times the cognitive network in PyTorch (eager and `torch.compile`) and ONNX Runtime (f32 and
dynamic int8) on the engine bench's batches, checks the replica against burn's outputs, and
prints one table with cogtraj's times of the same run (`perf/replica/run` calls it).

cogtraj's half is the `runtime_batches` example (`--cogtraj`, its binary): run once before the
other runtimes (it writes the batches and times burn and the engine) and once after (times
again), so that the table shows how far the host drifted while the others ran. The ratios
are against each of those two runs of engine-int8 on two threads.

Every runtime runs on `--threads` threads (default 2, both cores here); each time is the median
of `--runs` passes after 3 of warm-up (torch.compile compiles in its first pass). ONNX models
come from the default (`torch.export`) exporter; dynamic int8 is `quantize_dynamic` with int8
weights after ONNX Runtime's pre-processing.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from onnxruntime.quantization import QuantType, quantize_dynamic
from onnxruntime.quantization.shape_inference import quant_pre_process
from safetensors.torch import load_file

from cognitive import Cognitive

INPUTS = ["safety", "behaviour", "priority", "adjacency", "padding", "velocity"]
OUTPUTS = ["mu", "sigma", "rho", "log_p"]
# The bar for the replica: every output within 2e-5 of burn's.
PARITY = 2e-5


def median_ms(f, runs):
    """Median milliseconds of `runs` calls of `f` after 3 of warm-up."""
    for _ in range(3):
        f()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def ort_session(path, threads):
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def host_ticks():
    """`(wanted, steal)` clock ticks of every CPU so far, from `/proc/stat`, idle and iowait left
    out (as the Rust side's `HostTicks`); `None` where the kernel does not tell."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    except (OSError, ValueError, IndexError):
        return None
    return (sum(fields) - fields[3] - fields[4], fields[7]) if len(fields) == 8 else None


def cogtraj_times(binary, batches, weights):
    """Runs `runtime_batches` (writing the batches again, the same each time) and reads its
    medians: `{targets: {runtime: ms}}`."""
    subprocess.run([str(binary), "--out", str(batches), "--weights", str(weights)], check=True)
    return json.loads((batches / "cogtraj.json").read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cogtraj", type=Path, required=True, help="the runtime_batches example's binary")
    parser.add_argument("--batches", type=Path, required=True, help="directory for the batches")
    parser.add_argument("--weights", type=Path, required=True, help="model directory (model.json, model.safetensors)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=25)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    card = json.loads((args.weights / "model.json").read_text())["network"]["Cognitive"]
    if not all(card["switches"].values()):
        sys.exit("the replica covers the full model (ablation F) only")
    model = Cognitive(args.weights / "model.safetensors", heads=card["heads"], groups=card["decoder_groups"]).eval()
    before = cogtraj_times(args.cogtraj, args.batches, args.weights)
    rows, failed = [], False
    for path in sorted(args.batches.glob("batch-*.safetensors"), key=lambda p: int(p.stem.split("-")[1])):
        targets = path.stem.split("-")[1]
        tensors = load_file(path)
        inputs = [tensors[name] for name in INPUTS]
        with torch.inference_mode():
            got = model(*inputs)
        errors = {name: (g - tensors[name]).abs().max().item() for name, g in zip(OUTPUTS, got)}
        worst = max(errors.values())
        failed |= worst > PARITY
        print(f"{targets} targets, replica against burn, max |difference|: "
              + ", ".join(f"{k} {v:.2e}" for k, v in errors.items()))
        times = {}
        start = host_ticks()
        with torch.inference_mode():
            times["PyTorch eager"] = median_ms(lambda: model(*inputs), args.runs)
            compiled = torch.compile(model)
            times["PyTorch torch.compile"] = median_ms(lambda: compiled(*inputs), args.runs)
        with tempfile.TemporaryDirectory() as tmp:
            f32_path, int8_path = Path(tmp) / "f32.onnx", Path(tmp) / "int8.onnx"
            torch.onnx.export(model, tuple(inputs), str(f32_path), input_names=INPUTS, output_names=OUTPUTS)
            prepared = Path(tmp) / "prepared.onnx"
            quant_pre_process(str(f32_path), str(prepared))
            quantize_dynamic(str(prepared), str(int8_path), weight_type=QuantType.QInt8)
            feed = {name: t.numpy() for name, t in zip(INPUTS, inputs)}
            for name, onnx_path in [("ONNX Runtime f32", f32_path), ("ONNX Runtime dynamic int8", int8_path)]:
                session = ort_session(onnx_path, args.threads)
                out = session.run(OUTPUTS, feed)
                error = max(float(np.abs(o - tensors[k].numpy()).max()) for k, o in zip(OUTPUTS, out))
                print(f"  {name}: max |difference| from burn {error:.2e}")
                times[name] = median_ms(lambda: session.run(OUTPUTS, feed), args.runs)
        end = host_ticks()
        if start and end and end[0] > start[0]:
            print(f"  the host stole {100 * (end[1] - start[1]) / (end[0] - start[0]):.1f} % of the time the CPUs"
                  " wanted while these ran (hypervisor steal)")
        rows.append((targets, times))
    after = cogtraj_times(args.cogtraj, args.batches, args.weights)
    for targets, times in rows:
        for name in before[targets]:
            times[name] = (before[targets][name], after[targets][name])
    print(f"\nmedian ms of {args.runs} passes on {args.threads} threads (cogtraj's '1 thread' rows: one);"
          " cogtraj's rows: before / after the others")

    def show(value):
        return " / ".join(f"{v:.2f}" for v in value) if isinstance(value, tuple) else f"{value:.2f}"

    print("| runtime | " + " | ".join(f"{t} targets" for t, _ in rows) + " |")
    print("| --- | " + " | ".join("---" for _ in rows) + " |")
    for name in rows[0][1]:
        print(f"| {name} | " + " | ".join(show(times[name]) for _, times in rows) + " |")
    best = "engine-int8, 2 threads"
    for name in ["burn-f32", "PyTorch torch.compile", "ONNX Runtime f32", "ONNX Runtime dynamic int8"]:
        ratios = []
        for _, times in rows:
            other = times[name] if isinstance(times[name], tuple) else (times[name],) * 2
            ratios.append(" / ".join(f"{o / e:.1f}x" for o, e in zip(other, times[best])))
        print(f"| {name} / {best} | " + " | ".join(ratios) + " |")
    if failed:
        sys.exit(f"the replica differs from burn by more than {PARITY}")


if __name__ == "__main__":
    main()
