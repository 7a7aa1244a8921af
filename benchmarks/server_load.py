"""Load on the servers: concurrent clients for a bounded time against each real server, each
hosting a stand-in (not a model), with requests/s, latency, errors and the server's memory.

    .venv/bin/python benchmarks/server_load.py [--clients 32] [--duration 20] [--servers planner,policy,websocket]
        [--planner-latency-ms 10] [--policy-latency-ms 20] [--planner-max-queue N] [--max-rss-growth-mb 20] [--out DIR]

Servers, each started as its own process on 127.0.0.1:

- ``planner``: ``bridgelang serve-planner`` (``POST /v1/chat/completions``) with the stand-in
  planner ``standin-plan`` (``benchmarks/standin_planner_server.py``: a fixed plan after
  ``--planner-latency-ms``); each request carries a 224x224 PNG frame as a data URL.
- ``policy``: ``bridgelang serve-policy standin-image`` (OpenVLA's ``POST /act``, json-numpy),
  ``latency_ms`` = ``--policy-latency-ms`` per model call (per batch, standing for a GPU forward
  pass), batches up to 8.
- ``websocket``: the same stand-in on openpi's websocket protocol (msgpack-numpy).

Per server: one client for a quarter of ``--duration`` (the baseline), then ``--clients``
concurrent clients (threads, each with its own connection, sending the next request as soon as
the last is answered) for a short warm-up and then ``--duration`` seconds. Every answer is
checked (HTTP 200 and a plan; a finite 7-D action; a (10, 7) chunk); anything else, or an
exception, is an error, with its first messages printed. The server's resident memory
(``VmRSS`` of its process) is read after the warm-up, every half second while the clients run,
and at the end. The exit status is 1 when any measured request failed or the memory grew by
more than ``--max-rss-growth-mb`` from start to end.

Prints a table and writes ``server_load.json`` and ``.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import io
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
INSTRUCTION = "open the middle drawer of the cabinet"
KEY = "libero_goal_no_noops"
SERVERS = ("planner", "policy", "websocket")
FIRST_ERRORS = 5


# -- statistics ------------------------------------------------------------------------------
def percentile(values: list[float], q: float) -> float:
    """The q-th percentile (0-100) with linear interpolation between order statistics, as
    ``numpy.percentile`` computes it by default; NaN for no values."""
    if not 0 <= q <= 100:
        raise ValueError(f"q must be in [0, 100], got {q}")
    if not values:
        return math.nan
    ordered = sorted(values)
    rank = (len(ordered) - 1) * q / 100.0
    low = math.floor(rank)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (rank - low)


@dataclass
class Tally:
    """What the clients of one phase saw."""

    latencies_ms: list[float] = field(default_factory=list)  # of answered, checked requests
    errors: list[str] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)  # HTTP status (or "exception") -> requests
    wall_s: float = 0.0

    def merge(self, other: Tally) -> None:
        self.latencies_ms += other.latencies_ms
        self.errors += other.errors
        self.statuses.update(other.statuses)


def summarize(tally: Tally) -> dict:
    ok, failed = len(tally.latencies_ms), len(tally.errors)
    wall = tally.wall_s
    return {"requests": ok + failed, "ok": ok, "errors": failed,
            "requests_per_s": round((ok + failed) / wall, 2) if wall > 0 else math.nan,
            "p50_ms": round(percentile(tally.latencies_ms, 50), 2), "p99_ms": round(percentile(tally.latencies_ms, 99), 2),
            "max_ms": round(max(tally.latencies_ms), 2) if ok else math.nan,
            "statuses": {str(k): v for k, v in sorted(tally.statuses.items(), key=str)},
            "first_errors": list(dict.fromkeys(tally.errors))[:FIRST_ERRORS]}


# -- the server processes ----------------------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    """The resident set of process ``pid`` in MB, from ``/proc/<pid>/status`` (Linux)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS in /proc/{pid}/status")


class Server:
    """A server process, handed over once ``health`` answers 200; its output goes to a log file."""

    def __init__(self, argv: list[str], health: str, what: str, startup_s: float):
        self.what, self.log = what, tempfile.NamedTemporaryFile("w+", prefix="server-load-", suffix=".log")
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(argv, env=env, cwd=ROOT, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + startup_s
        while True:
            try:
                with urllib.request.urlopen(health, timeout=5) as r:
                    if r.status == 200:
                        return
            except OSError:  # not listening yet, or 503 while the model loads
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"{what} did not come up ({'exited' if self.proc.poll() is not None else 'no answer'} "
                                   f"at {health} in {startup_s:g} s): {self.log_tail()}")
            time.sleep(0.2)

    def rss_mb(self) -> float:
        return rss_mb(self.proc.pid)

    def log_tail(self, chars: int = 2000) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()[-chars:]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        self.log.close()


class RssMonitor:
    """The server's RSS every ``every_s`` seconds while the clients run: its peak and samples."""

    def __init__(self, server: Server, every_s: float = 0.5):
        self.server, self.every_s, self.samples = server, every_s, []
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._done.wait(self.every_s):
            self.samples.append(self.server.rss_mb())

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()


# -- the clients -----------------------------------------------------------------------------
class BadAnswer(Exception):
    """A request answered with something other than what the protocol promises."""

    def __init__(self, message: str, status="exception"):
        super().__init__(message)
        self.status = status


def the_image() -> np.ndarray:
    """A 224x224 RGB frame of seeded noise: an image that does not compress, as a camera frame hardly does."""
    return np.random.default_rng(7).integers(0, 256, size=(224, 224, 3), dtype=np.uint8)


def planner_body(image: np.ndarray, model: str) -> bytes:
    from PIL import Image

    png = io.BytesIO()
    Image.fromarray(image).save(png, format="PNG")
    url = "data:image/png;base64," + base64.b64encode(png.getvalue()).decode()
    content = [{"type": "image_url", "image_url": {"url": url}}, {"type": "text", "text": f"Task: {INSTRUCTION}"}]
    return json.dumps({"model": model, "messages": [{"role": "user", "content": content}], "temperature": 0,
                       "max_tokens": 256}).encode()


class PlannerClient:
    def __init__(self, url: str, body: bytes, timeout_s: float):
        import httpx

        self.http, self.url, self.body = httpx.Client(timeout=timeout_s), f"{url}/v1/chat/completions", body

    def call(self) -> int:
        r = self.http.post(self.url, content=self.body, headers={"Content-Type": "application/json"})
        if r.status_code != 200:
            raise BadAnswer(f"HTTP {r.status_code}: {r.text[:160]}", r.status_code)
        text = r.json()["choices"][0]["message"]["content"]
        if INSTRUCTION not in text:
            raise BadAnswer(f"the plan lacks the task: {text[:120]!r}", r.status_code)
        return r.status_code

    def close(self) -> None:
        self.http.close()


class ActClient:
    def __init__(self, url: str, body: bytes, timeout_s: float):
        import httpx

        self.http, self.url, self.body = httpx.Client(timeout=timeout_s), f"{url}/act", body

    def call(self) -> int:
        import json_numpy

        r = self.http.post(self.url, content=self.body, headers={"Content-Type": "application/json"})
        if r.status_code != 200:
            raise BadAnswer(f"HTTP {r.status_code}: {r.text[:160]}", r.status_code)
        action = json_numpy.loads(r.content)
        if isinstance(action, str) or np.shape(action) != (7,) or not np.isfinite(action).all():
            raise BadAnswer(f"not a finite 7-D action: {str(action)[:120]}", r.status_code)
        return r.status_code

    def close(self) -> None:
        self.http.close()


class WebsocketClient:
    def __init__(self, port: int, frame: bytes, timeout_s: float):
        import websockets.sync.client

        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(websockets.sync.client.connect(
            f"ws://127.0.0.1:{port}", compression=None, max_size=None, open_timeout=timeout_s))
        self.timeout_s, self.frame = timeout_s, frame
        self.ws.recv(timeout=timeout_s)  # the server's metadata comes first

    def call(self) -> str:
        from openpi_client import msgpack_numpy

        self.ws.send(self.frame)
        answer = self.ws.recv(timeout=self.timeout_s)
        if isinstance(answer, str):  # openpi's convention: the traceback as text, then the connection closes
            raise BadAnswer(f"the server sent a traceback: {answer.strip().splitlines()[-1][:160]}")
        chunk = np.asarray(msgpack_numpy.unpackb(answer)["actions"])
        if chunk.shape != (10, 7) or not np.isfinite(chunk).all():
            raise BadAnswer(f"not a finite (10, 7) chunk: shape {chunk.shape}")
        return "ok"

    def close(self) -> None:
        self._stack.close()


def phase(clients: list, seconds: float) -> Tally:
    """Every client sends requests back to back for ``seconds``, all starting together."""
    tallies = [Tally() for _ in clients]
    barrier = threading.Barrier(len(clients) + 1)
    stop = [math.inf]

    def drive(client, tally: Tally) -> None:
        barrier.wait()
        while time.perf_counter() < stop[0]:
            t = time.perf_counter()
            try:
                tally.statuses[client.call()] += 1
                tally.latencies_ms.append((time.perf_counter() - t) * 1000)
            except BadAnswer as exc:
                tally.statuses[exc.status] += 1
                tally.errors.append(str(exc))
            except Exception as exc:  # noqa: BLE001 - a timeout or a dropped connection is an error, counted
                tally.statuses["exception"] += 1
                tally.errors.append(f"{type(exc).__name__}: {exc}"[:200])

    threads = [threading.Thread(target=drive, args=(c, t), daemon=True) for c, t in zip(clients, tallies)]
    for t in threads:
        t.start()
    stop[0] = time.perf_counter() + seconds
    barrier.wait()
    start = time.perf_counter()
    for t in threads:
        t.join()
    total = Tally(wall_s=time.perf_counter() - start)
    for tally in tallies:
        total.merge(tally)
    return total


# -- one server under load ---------------------------------------------------------------------
def start(kind: str, args) -> tuple[Server, callable]:
    """The server ``kind`` and a function that makes one connected client for it."""
    port, image, py = free_port(), the_image(), sys.executable
    if kind == "planner":
        queue = ["--max-queue", str(args.planner_max_queue)] if args.planner_max_queue else []
        server = Server([py, str(ROOT / "benchmarks" / "standin_planner_server.py"), "--port", str(port),
                         "--planner-option", f"latency_ms={args.planner_latency_ms}", *queue],
                        f"http://127.0.0.1:{port}/health", "serve-planner (standin-plan)", args.startup_s)
        body = planner_body(image, "standin-plan")
        return server, lambda: PlannerClient(f"http://127.0.0.1:{port}", body, args.timeout_s)
    protocol = "http" if kind == "policy" else "websocket"
    server = Server([py, "-m", "bridgelang.cli", "serve-policy", "standin-image", "--port", str(port), "--protocol",
                     protocol, "--policy-option", f"latency_ms={args.policy_latency_ms}", "--max-batch", "8"],
                    f"http://127.0.0.1:{port}/{'health' if protocol == 'http' else 'healthz'}",
                    f"serve-policy standin-image ({protocol})", args.startup_s)
    if kind == "policy":
        import json_numpy

        body = json_numpy.dumps({"image": image, "instruction": INSTRUCTION, "unnorm_key": KEY}).encode()
        return server, lambda: ActClient(f"http://127.0.0.1:{port}", body, args.timeout_s)
    from openpi_client import msgpack_numpy

    frame = msgpack_numpy.packb({"observation/image": image, "observation/wrist_image": image,
                                 "observation/state": np.zeros(8), "prompt": INSTRUCTION})
    return server, lambda: WebsocketClient(port, frame, args.timeout_s)


def load(kind: str, args) -> dict:
    server, connect = start(kind, args)
    with server:
        rss_loaded = server.rss_mb()
        one = [connect()]
        try:  # the first request pays for what the server imports lazily; not a request under load
            one[0].call()
        except Exception as exc:  # noqa: BLE001 - reported with the server's log, the run stops
            raise RuntimeError(f"{server.what}: the first request failed: {exc}; its log: {server.log_tail()}") from exc
        baseline = summarize(phase(one, max(2.0, args.duration / 4)))
        clients = one + [connect() for _ in range(args.clients - 1)]
        warm = summarize(phase(clients, args.warmup))
        rss_start = server.rss_mb()
        with RssMonitor(server) as monitor:
            loaded = summarize(phase(clients, args.duration))
        rss_end = server.rss_mb()
        for c in clients:
            c.close()
        batches = batch_sizes(server, kind)
        log = server.log_tail() if loaded["errors"] or warm["errors"] or baseline["errors"] else ""
    return {"server": server.what, "baseline_1_client": baseline, "warmup": warm, "loaded": loaded,
            "rss_mb": {"loaded": round(rss_loaded, 1), "start": round(rss_start, 1), "end": round(rss_end, 1),
                       "peak": round(max(monitor.samples + [rss_start, rss_end]), 1),
                       "growth": round(rss_end - rss_start, 1)},
            "batch_sizes": batches, "server_log_tail": log}


def batch_sizes(server: Server, kind: str) -> dict:
    """The batch sizes the ``/act`` server made over the whole run (its ``/health`` counts them)."""
    if kind != "policy":
        return {}
    port = server.proc.args[server.proc.args.index("--port") + 1]
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=10) as r:
        return dict(sorted((int(k), v) for k, v in json.loads(r.read())["batch_sizes"].items()))


# -- the report -------------------------------------------------------------------------------
def verdicts(results: dict, max_growth_mb: float) -> list[str]:
    """Why the run fails: measured errors, or memory that grew past the bound; empty when it passes."""
    out = []
    for kind, r in results.items():
        for name in ("baseline_1_client", "warmup", "loaded"):
            if r[name]["errors"]:
                out.append(f"{kind} ({name}): {r[name]['errors']} of {r[name]['requests']} requests failed")
        if r["rss_mb"]["growth"] > max_growth_mb:
            out.append(f"{kind}: RSS grew {r['rss_mb']['growth']:.1f} MB under load (bound {max_growth_mb:g} MB)")
    return out


def markdown(result: dict) -> str:
    a = result["args"]
    lines = ["# Load on the servers", "",
             f"Stand-ins, not models: planner `standin-plan` ({a['planner_latency_ms']:g} ms per plan, one at a time), "
             f"policy `standin-image` ({a['policy_latency_ms']:g} ms per model call, batches up to 8); loopback; "
             f"{result['machine']}. {a['clients']} concurrent clients for {a['duration']:g} s per server after a "
             f"{a['warmup']:g} s warm-up; the baseline is one client for {max(2.0, a['duration'] / 4):g} s.", "",
             "| server | clients | requests | requests/s | p50 ms | p99 ms | errors | 429 | RSS start MB | RSS end MB "
             "| RSS peak MB |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in result["servers"].values():
        for label, row in (("1", r["baseline_1_client"]), (str(a["clients"]), r["loaded"])):
            mem = (f"{r['rss_mb']['start']} | {r['rss_mb']['end']} | {r['rss_mb']['peak']}" if label != "1"
                   else "| |")
            lines.append(f"| {r['server']} | {label} | {row['requests']} | {row['requests_per_s']} | {row['p50_ms']} | "
                         f"{row['p99_ms']} | {row['errors']} | {row['statuses'].get('429', 0)} | {mem} |")
    lines.append("")
    for kind, r in result["servers"].items():
        one, many = r["baseline_1_client"]["requests_per_s"], r["loaded"]["requests_per_s"]
        extra = f"; batch sizes {r['batch_sizes']}" if r["batch_sizes"] else ""
        lines.append(f"- {kind}: {a['clients']} clients give {many / one:.2f}x one client's requests/s" + extra)
        for e in r["loaded"]["first_errors"]:
            lines.append(f"  - error: `{e}`")
    lines += ["", f"Verdict: {'; '.join(result['failures']) or 'errors 0, memory within the bound'} "
                  f"(bound: RSS growth at most {a['max_rss_growth_mb']:g} MB from start to end)."]
    return "\n".join(lines) + "\n"


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=32)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of load per server (default 20)")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds of load before memory is read (default 3)")
    ap.add_argument("--servers", default=",".join(SERVERS), help=f"some of {','.join(SERVERS)}")
    ap.add_argument("--planner-latency-ms", type=float, default=10.0, help="the stand-in planner's cost per plan")
    ap.add_argument("--policy-latency-ms", type=float, default=20.0, help="the stand-in policy's cost per batch")
    ap.add_argument("--planner-max-queue", type=int, default=None,
                    help="serve-planner's --max-queue (default: the server's own default)")
    ap.add_argument("--max-rss-growth-mb", type=float, default=20.0,
                    help="fail when a server's RSS grows more than this from start to end (default 20)")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="a request's timeout (default 60)")
    ap.add_argument("--startup-s", type=float, default=300.0, help="how long a server may take to come up")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "benchmarks")
    args = ap.parse_args(argv)
    kinds = [s.strip() for s in args.servers.split(",") if s.strip()]
    bad = [k for k in kinds if k not in SERVERS]
    if bad or not kinds:
        ap.error(f"--servers: expected some of {', '.join(SERVERS)}, got {args.servers!r}")
    if args.clients < 1 or args.duration <= 0 or args.warmup < 0:
        ap.error(f"need --clients >= 1, --duration > 0, --warmup >= 0; got {args.clients}, {args.duration}, "
                 f"{args.warmup}")
    args.kinds = kinds
    return args


def main(argv=None) -> int:
    args = parse(argv)
    sys.path.insert(0, str(ROOT))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    load_avg = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    result = {"args": {k: v for k, v in vars(args).items() if k not in ("out", "kinds")},
              "machine": f"{os.cpu_count()} CPUs, no GPU, load average {load_avg} at the start"}
    try:
        result["servers"] = {kind: load(kind, args) for kind in args.kinds}
    except RuntimeError as exc:  # a server that does not come up or fails its first request
        print(f"server_load: error: {exc}", file=sys.stderr)
        return 2
    result["failures"] = verdicts(result["servers"], args.max_rss_growth_mb)
    text = markdown(result)
    print(text)
    for kind, r in result["servers"].items():
        if r["server_log_tail"]:
            print(f"--- {kind} server log (tail) ---\n{r['server_log_tail']}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "server_load.json").write_text(json.dumps(result, indent=1, default=str))
    (args.out / "server_load.md").write_text(text)
    print("FAILED: " + "; ".join(result["failures"]) if result["failures"] else "passed: errors 0, memory flat")
    return 1 if result["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
