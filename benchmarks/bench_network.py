"""Speed of the landmark + category network on this CPU: PyTorch eager vs onnxruntime, and one training step.

Prints Markdown tables of medians. For each configuration (paper ``cml_vgg16_orn`` at 224, CPU-size ``small`` at
128): forward latency at batch 1 and throughput at batch 16 in eager mode (as trained: A-ORConv banks rebuilt each
call), eager with the banks folded into plain convolutions, and onnxruntime on the exported file, with the ratio
eager / onnxruntime. Then one training step (forward + backward + SGD step with momentum) per configuration, in a
fresh subprocess: the step time is the median over steps after the first; the memory is the growth of the process's
peak resident set size during the first step (Linux ``VmHWM`` in ``/proc/self/status``, reset through
``/proc/self/clear_refs`` just before it) over the resident size before it (model and batch already allocated). It
therefore counts a step's activations and temporaries plus the gradients and momentum buffers (2 × the parameters)
created by that step.

The machine is shared with other jobs: the load average is printed with the tables, and the forward variants are
timed round-robin so that load changes hit them alike.

Usage: ``python benchmarks/bench_network.py [--repeats 5] [--threads 1] [--paper-train-batch 4] [--only small]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from cml.models import LandmarkCategoryLoss, build_model
from cml.models.orconv import to_plain_modules
from cml.robot.perception import OnnxLandmarkDetector
from cml.train.export import export_onnx

CONFIGS: dict[str, dict[str, Any]] = {
    "paper cml_vgg16_orn": {"name": "cml_vgg16_orn", "input_size": 224},
    "CPU-size small": {"name": "small", "input_size": 128},
}


def interleaved_medians(fns: list[Callable[[], object]], repeats: int, warmup: int = 1) -> list[float]:
    """Median wall time (s) of each function, timed round-robin (one call of each per round) so that a change of
    machine load during the run affects every variant alike."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def forward_rows(label: str, name: str, size: int, repeats: int, threads: int) -> list[list[str]]:
    torch.manual_seed(0)
    model = build_model(name).eval()
    folded = to_plain_modules(model)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(model, Path(tmp) / f"{name}.onnx", input_size=size)
        det = OnnxLandmarkDetector(path, intra_op_threads=threads)
        rows = []
        for batch, reps in ((1, repeats), (16, max(3, repeats // 2))):
            x = torch.randn(batch, 3, size, size)
            xn = x.numpy()
            with torch.inference_mode():
                t_eager, t_folded, t_ort = interleaved_medians(
                    [lambda: model(x), lambda: folded(x), lambda: det.run(xn)], reps  # noqa: B023
                )
            if batch == 1:
                cells = [f"{1e3 * t:.1f} ms" for t in (t_eager, t_folded, t_ort)]
                metric = "latency, batch 1"
            else:
                cells = [f"{batch / t:.1f} img/s" for t in (t_eager, t_folded, t_ort)]
                metric = "throughput, batch 16"
            rows.append([label, str(size), metric, *cells, f"{t_eager / t_ort:.2f}x", f"{t_folded / t_ort:.2f}x"])
    return rows


def _rss_kib(field: str) -> int:
    """``VmRSS`` / ``VmHWM`` of this process in KiB (Linux ``/proc/self/status``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def _train_step_child(name: str, size: int, batch: int, repeats: int, threads: int, queue: Any) -> None:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = build_model(name, num_attributes=0).train()
    loss_fn = LandmarkCategoryLoss()
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)
    x = torch.randn(batch, 3, size, size)
    targets = {
        "heatmaps": torch.rand(batch, 8, size, size),
        "visible": torch.ones(batch, 8),
        "category": torch.randint(0, 50, (batch,)),
    }

    def step() -> None:
        loss = loss_fn(model(x), targets)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    Path("/proc/self/clear_refs").write_text("5")  # reset the peak RSS (VmHWM) to the current RSS
    before_kib = _rss_kib("VmRSS")
    t0 = time.perf_counter()
    step()  # the first step allocates activations, gradients and the SGD momentum buffers
    first = time.perf_counter() - t0
    peak_kib = _rss_kib("VmHWM")
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    queue.put((statistics.median(times), first, (peak_kib - before_kib) / 1024.0, peak_kib / 1024.0))


def train_row(label: str, name: str, size: int, batch: int, repeats: int, threads: int) -> list[str]:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_train_step_child, args=(name, size, batch, repeats, threads, queue))
    proc.start()
    t, first, delta_mib, peak_mib = queue.get()
    proc.join()
    return [
        label, str(size), str(batch), f"{t:.3f} s", f"{first:.3f} s", f"{batch / t:.1f} img/s", f"{delta_mib:,.0f}",
        f"{peak_mib:,.0f}",
    ]  # fmt: skip


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per measurement (batch 16: half)")
    parser.add_argument("--paper-train-batch", type=int, default=4, help="training-step batch of the paper config")
    parser.add_argument("--small-train-batch", type=int, default=16)
    parser.add_argument("--only", choices=["paper", "small"], default=None)
    # Default 1: this shared 2-core machine gives about one core of real throughput, and multi-threaded torch slows
    # down badly when the cores are oversubscribed (its per-operator thread barriers wait for descheduled threads).
    parser.add_argument("--threads", type=int, default=1, help="torch and onnxruntime intra-op threads (default 1)")
    args = parser.parse_args()
    threads = args.threads
    torch.set_num_threads(threads)
    configs = {k: v for k, v in CONFIGS.items() if args.only is None or args.only in k}
    print(f"torch {torch.__version__}, onnxruntime threads = torch threads = {threads}, CPU only (no GPU)")
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs\n")
    rows: list[list[str]] = []
    for label, cfg in configs.items():
        rows += forward_rows(label, cfg["name"], cfg["input_size"], args.repeats, threads)
    header = ["config", "input", "metric", "eager", "eager, folded banks", "onnxruntime", "eager / ORT",
              "folded / ORT"]  # fmt: skip
    print("### Forward pass (median of repeats)\n")
    print(table(header, rows))
    train_rows = []
    for label, cfg in configs.items():
        batch = args.paper_train_batch if cfg["name"] == "cml_vgg16_orn" else args.small_train_batch
        train_rows.append(train_row(label, cfg["name"], cfg["input_size"], batch, max(2, args.repeats // 2), threads))
    print("\n### One training step: forward + backward + SGD step (median); memory from /proc/self/status VmHWM\n")
    header = ["config", "input", "batch", "step time", "first step", "images/s", "first-step peak RSS growth (MiB)",
              "peak RSS (MiB)"]  # fmt: skip
    print(table(header, train_rows))
    print(f"\nload average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
