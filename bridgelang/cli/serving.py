"""``serve-policy NAME``: a servable policy behind OpenVLA's ``/act`` route, openpi's websocket or as a
vla-eval model server; ``serve-planner-proxy``: a planner in front of any vla-eval model server."""

from __future__ import annotations

from types import SimpleNamespace

from bridgelang.cli.common import add
from bridgelang.core.case import MODES
from bridgelang.planners import PLANNERS
from bridgelang.policies import POLICIES
from bridgelang.runner.config import key_values
from bridgelang.serve.hosted import servable
from bridgelang.serve.policy import serve


def add_parsers(sub) -> None:
    p = add(sub, "serve-policy", "serve a policy on OpenVLA's /act route (or openpi's websocket protocol, batching "
                                 "concurrent requests), or as a vla-eval model server", run_serve_policy)
    p.add_argument("name", help="a servable policy: standin-image, openvla-local; with --protocol vla-eval any policy "
                                "that is not privileged")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--protocol", default="http", choices=("http", "websocket", "vla-eval"),
                   help="http: OpenVLA's POST /act with json-numpy; websocket: openpi's msgpack-numpy framing; "
                        "vla-eval: allenai's vla-eval model-server protocol (its own server, one action per "
                        "observation)")
    p.add_argument("--max-batch", type=int, default=8, help="largest batch of concurrent requests per model call")
    p.add_argument("--max-wait-ms", type=float, default=2.0, help="how long a batch waits for more requests (ms)")
    p.add_argument("--path", help="checkpoint folder (openvla-local), same as --policy-option path=")
    p.add_argument("--trust-remote-code", action="store_true",
                   help="let the checkpoint's own model code run (openvla-local needs it; read that code first)")
    p.add_argument("--policy-option", action="append", default=[], metavar="KEY=VALUE",
                   help="policy option, repeatable")
    p = add(sub, "serve-planner-proxy", "a vla-eval model server that plans from each episode's first frame, fuses the "
                                        "plan into the instruction and plays the episode on an upstream vla-eval "
                                        "model server", run_serve_planner_proxy)
    p.add_argument("--upstream", required=True, metavar="ws://HOST:PORT", help="the vla-eval model server that acts")
    p.add_argument("--planner", required=True, help="a planner that plans from the first frame: hf, openai (none: "
                                                    "with --mode none or blank)")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                   help="planner option, repeatable")
    p.add_argument("--mode", default="cleaned", choices=[m for m in MODES if m != "other_plan"],
                   help="fusion mode (default cleaned, the paper's)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8001)
    p.add_argument("--record", default="reports/planner_proxy.jsonl",
                   help="a JSON line per episode: the original and the fused instruction, the plan, what went upstream")
    p.add_argument("--timeout-s", type=float, default=30.0, help="the upstream's answer timeout (s)")
    p.add_argument("--retries", type=int, default=3, help="attempts to connect upstream at an episode's start")


def run_serve_policy(args) -> int:
    options = key_values(args.policy_option, "--policy-option")
    if args.path:
        options["path"] = args.path
    if args.trust_remote_code:
        options["trust_remote_code"] = "true"
    if args.protocol == "vla-eval":
        return serve_vla_eval(args, options)
    policy = POLICIES.build(args.name, **options)
    servable(policy, args.protocol)  # refuse an unservable policy before loading anything
    policy.health()  # openvla-local loads its checkpoint and runs its self-check here
    route = "/act" if args.protocol == "http" else " (websocket)"
    scheme = "http" if args.protocol == "http" else "ws"
    print(f"serving policy {policy.info.name} ({policy.info.kind}) on {scheme}://{args.host}:{args.port}{route}, "
          f"batches up to {args.max_batch} within {args.max_wait_ms:g} ms", flush=True)
    serve(policy, args.host, args.port, args.protocol, args.max_batch, args.max_wait_ms)
    return 0


def serve_vla_eval(args, options: dict) -> int:
    from bridgelang.serve import vla_eval_server

    info = getattr(POLICIES.factory(args.name), "info", None)
    if info is not None:
        vla_eval_server.check_servable(info)  # refuse a privileged policy before building it
    POLICIES.options(args.name, options)  # options checked before anything loads

    def build():
        return POLICIES.build(args.name, **options)

    policy = build()
    vla_eval_server.check_servable(policy.info)
    policy.health()
    server = vla_eval_server.policy_server(policy, build)
    print(f"serving policy {policy.info.name} ({policy.info.kind}) as a vla-eval model server "
          f"({type(server).__name__}) on ws://{args.host}:{args.port}, GET /health", flush=True)
    vla_eval_server.serve(server, args.host, args.port)
    return 0


def run_serve_planner_proxy(args) -> int:
    from bridgelang.serve import vla_eval_proxy

    vla_eval_proxy.check_upstream(args.upstream)
    info = getattr(PLANNERS.factory(args.planner), "info", None)
    if info is not None:  # refuse a privileged planner or an impossible mode before building anything
        vla_eval_proxy.check_proxy(SimpleNamespace(info=info), args.mode)
    planner = PLANNERS.build(args.planner, **key_values(args.planner_option))
    vla_eval_proxy.check_proxy(planner, args.mode)
    proxy = vla_eval_proxy.planner_proxy(planner, args.mode, args.upstream, timeout_s=args.timeout_s,
                                         retries=args.retries, record=args.record)
    print(f"serving planner {planner.info.name} (mode {args.mode}) as a vla-eval model server ({type(proxy).__name__}) "
          f"on ws://{args.host}:{args.port} in front of {args.upstream} ({proxy.upstream_hello.get('model_server')}); "
          f"episodes recorded in {args.record}", flush=True)
    vla_eval_proxy.serve(proxy, args.host, args.port)
    return 0
