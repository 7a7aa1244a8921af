"""What a policy server costs: the ``/act`` round trip on loopback against an in-process call,
and the batching server's throughput with 8 concurrent clients against 1.

    .venv/bin/python benchmarks/policy_transport.py [--calls 300] [--latency-ms 20] [--out DIR]

1. Overhead. The same 224x224 image (a real LIBERO first frame, OpenVLA-preprocessed, from
   ``fixtures/openvla_preprocess/``) and instruction, ``--calls`` times each way, in one run:
   the stand-in model called in-process (``StandinImagePolicy.act_batch``), then through
   ``bridgelang serve-policy standin-image`` over ``POST /act`` (the ``openvla`` client's
   encoding, json-numpy, and its transport), and over openpi's websocket (msgpack-numpy, the
   ``openpi`` client's connection). The overhead is the median round trip minus the median
   in-process call (goal: at most 5 ms for ``/act``). The servers run with ``--max-wait-ms 0``:
   a lone client's request goes to the model at once.
2. Batching. The stand-in is given a fixed ``--latency-ms`` per model call (per batch, standing
   for a GPU forward pass whose cost hardly grows with the batch), served with ``--max-batch 8``;
   1 client, then 8 concurrent clients (threads, each with its own connection) send
   ``--requests`` requests each; requests per second and the batch sizes the server saw. The
   same 8 clients against ``--max-batch 1`` are the unbatched baseline.

Prints a table and writes ``policy_transport.json`` and ``.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

INSTRUCTION = "open the middle drawer of the cabinet"
KEY = "libero_goal_no_noops"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, *args: str, protocol: str = "http"):
        self.port = free_port()
        health = f"http://127.0.0.1:{self.port}/{'health' if protocol == 'http' else 'healthz'}"
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", "bridgelang.cli", "serve-policy", "standin-image", "--port",
                                      str(self.port), "--protocol", protocol, *args], env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(300):
            try:
                with urllib.request.urlopen(health, timeout=1):
                    return
            except OSError:
                time.sleep(0.1)
        raise RuntimeError(f"serve-policy did not come up on port {self.port}")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def health(self) -> dict:
        with urllib.request.urlopen(f"{self.url}/health", timeout=5) as r:
            return json.loads(r.read())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.terminate()
        self.proc.wait(timeout=20)


def the_image() -> np.ndarray:
    from bridgelang.policies.openvla.preprocess import openvla_image

    raw = np.load(ROOT / "fixtures" / "openvla_preprocess" / "inputs.npz")["raw"][2]  # libero_goal t00
    return openvla_image(np.ascontiguousarray(raw[::-1, ::-1]))


def timed(fn, n: int) -> list[float]:
    fn()  # warm: connections, caches
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1000)
    return out


def summary(ms: list[float]) -> dict:
    q = np.percentile(ms, [50, 90])
    return {"median_ms": round(float(q[0]), 3), "p90_ms": round(float(q[1]), 3), "mean_ms": round(statistics.fmean(ms), 3),
            "n": len(ms)}


def overhead(calls: int) -> dict:
    from bridgelang.policies import POLICIES
    from bridgelang.policies.openpi.client import OpenPIClient
    from bridgelang.policies.standin import StandinImagePolicy

    image = the_image()
    payload = {"image": image, "instruction": INSTRUCTION, "unnorm_key": KEY}
    local = StandinImagePolicy()
    rows = {"in-process": summary(timed(lambda: local.act_batch([payload]), calls))}
    with Server("--max-wait-ms", "0") as server:
        client = POLICIES.build("openvla", url=server.url, unnorm_key=KEY)
        client.reset(INSTRUCTION, 7, suite="libero_goal")
        rows["/act (json-numpy)"] = summary(timed(lambda: client.model_action(image, INSTRUCTION), calls))
        enc = POLICIES.build("openvla", url=server.url, unnorm_key=KEY, encoded="true")
        rows["/act (encoded)"] = summary(timed(lambda: enc.model_action(image, INSTRUCTION), calls))
    element = {"observation/image": image, "observation/wrist_image": image, "observation/state": np.zeros(8),
               "prompt": INSTRUCTION}
    with Server("--max-wait-ms", "0", protocol="websocket") as server:
        ws = OpenPIClient(port=server.port)
        rows["websocket (msgpack)"] = summary(timed(lambda: ws._infer(element), calls))
        ws.close()
    base = rows["in-process"]["median_ms"]
    for name, row in rows.items():
        row["overhead_ms"] = round(row["median_ms"] - base, 3)
    return rows


def throughput(clients: int, requests: int, latency_ms: float, max_batch: int) -> dict:
    from bridgelang.policies import POLICIES

    image = the_image()
    with Server("--policy-option", f"latency_ms={latency_ms}", "--max-batch", str(max_batch), "--max-wait-ms", "2") as server:
        workers = [POLICIES.build("openvla", url=server.url, unnorm_key=KEY) for _ in range(clients)]
        for w in workers:
            w.model_action(image, INSTRUCTION)  # warm each connection
        start = server.health()["batch_sizes"]
        barrier, errors = threading.Barrier(clients + 1), []

        def run(w):
            barrier.wait()
            try:
                for _ in range(requests):
                    w.model_action(image, INSTRUCTION)
            except Exception as exc:  # noqa: BLE001 - reported, not hidden
                errors.append(repr(exc))

        threads = [threading.Thread(target=run, args=(w,)) for w in workers]
        for t in threads:
            t.start()
        barrier.wait()
        t0 = time.perf_counter()
        for t in threads:
            t.join()
        wall = time.perf_counter() - t0
        sizes = {int(k): v - start.get(k, 0) for k, v in server.health()["batch_sizes"].items() if v - start.get(k, 0)}
    total = clients * requests
    return {"clients": clients, "max_batch": max_batch, "requests": total, "wall_s": round(wall, 3),
            "requests_per_s": round(total / wall, 2), "mean_batch": round(total / max(1, sum(sizes.values())), 2),
            "batch_sizes": dict(sorted(sizes.items())), "errors": errors}


def markdown(result: dict) -> str:
    lines = ["# Policy server: round-trip overhead and batching", "",
             f"Stand-in model `standin-image` (not a VLA); loopback; {result['machine']}.", "",
             f"## Round trip, one client, {result['calls']} calls each, 224x224 image", "",
             "| path | median ms | p90 ms | overhead over in-process (median) ms |", "|---|---:|---:|---:|"]
    for name, r in result["overhead"].items():
        lines.append(f"| {name} | {r['median_ms']:.3f} | {r['p90_ms']:.3f} | {r['overhead_ms']:.3f} |")
    lines += ["", f"## Throughput, model call {result['latency_ms']:g} ms per batch", "",
              "| clients | max batch | requests | wall s | requests/s | mean batch |", "|---:|---:|---:|---:|---:|---:|"]
    for r in result["throughput"]:
        lines.append(f"| {r['clients']} | {r['max_batch']} | {r['requests']} | {r['wall_s']} | {r['requests_per_s']} | "
                     f"{r['mean_batch']} |")
    lines += ["", f"8 clients against 1, batched: **{result['speedup_8_vs_1']:.2f}x** the throughput "
                  f"(unbatched: {result['speedup_8_unbatched_vs_1']:.2f}x)."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--requests", type=int, default=40, help="requests per client in the throughput runs")
    ap.add_argument("--latency-ms", type=float, default=20.0, help="the stand-in's cost per model call")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "benchmarks")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    result = {"calls": args.calls, "latency_ms": args.latency_ms, "machine": f"{os.cpu_count()} CPUs, no GPU",
              "overhead": overhead(args.calls)}
    result["throughput"] = [throughput(1, args.requests, args.latency_ms, 8),
                            throughput(8, args.requests, args.latency_ms, 8),
                            throughput(8, args.requests, args.latency_ms, 1)]
    one, eight, unbatched = (r["requests_per_s"] for r in result["throughput"])
    result["speedup_8_vs_1"], result["speedup_8_unbatched_vs_1"] = eight / one, unbatched / one
    act = result["overhead"]["/act (json-numpy)"]["overhead_ms"]
    result["goal"] = {"act_overhead_ms_max": 5.0, "met": act <= 5.0}
    text = markdown(result)
    print(text)
    print(f"/act overhead {act:.2f} ms (goal <= 5 ms: {'met' if act <= 5.0 else 'MISSED'}); "
          f"8 clients vs 1: {result['speedup_8_vs_1']:.2f}x")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "policy_transport.json").write_text(json.dumps(result, indent=1))
    (args.out / "policy_transport.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
