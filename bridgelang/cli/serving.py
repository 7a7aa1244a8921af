"""``serve-policy NAME``: a servable policy behind OpenVLA's ``/act`` route or openpi's websocket."""

from __future__ import annotations

from bridgelang.cli.common import add
from bridgelang.policies import POLICIES
from bridgelang.runner.config import key_values
from bridgelang.serve.hosted import servable
from bridgelang.serve.policy import serve


def add_parsers(sub) -> None:
    p = add(sub, "serve-policy", "serve a policy on OpenVLA's /act route (or openpi's websocket protocol), batching "
                                 "concurrent requests", run_serve_policy)
    p.add_argument("name", help="a servable policy: standin-image, openvla-local")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--protocol", default="http", choices=("http", "websocket"),
                   help="http: OpenVLA's POST /act with json-numpy; websocket: openpi's msgpack-numpy framing")
    p.add_argument("--max-batch", type=int, default=8, help="largest batch of concurrent requests per model call")
    p.add_argument("--max-wait-ms", type=float, default=2.0, help="how long a batch waits for more requests (ms)")
    p.add_argument("--path", help="checkpoint folder (openvla-local), same as --policy-option path=")
    p.add_argument("--trust-remote-code", action="store_true",
                   help="let the checkpoint's own model code run (openvla-local needs it; read that code first)")
    p.add_argument("--policy-option", action="append", default=[], metavar="KEY=VALUE", help="policy option, repeatable")


def run_serve_policy(args) -> int:
    options = key_values(args.policy_option, "--policy-option")
    if args.path:
        options["path"] = args.path
    if args.trust_remote_code:
        options["trust_remote_code"] = "true"
    policy = POLICIES.build(args.name, **options)
    servable(policy, args.protocol)  # refuse an unservable policy before loading anything
    policy.health()  # openvla-local loads its checkpoint and runs its self-check here
    route = "/act" if args.protocol == "http" else " (websocket)"
    scheme = "http" if args.protocol == "http" else "ws"
    print(f"serving policy {policy.info.name} ({policy.info.kind}) on {scheme}://{args.host}:{args.port}{route}, "
          f"batches up to {args.max_batch} within {args.max_wait_ms:g} ms", flush=True)
    serve(policy, args.host, args.port, args.protocol, args.max_batch, args.max_wait_ms)
    return 0
