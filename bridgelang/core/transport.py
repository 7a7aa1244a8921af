"""HTTP to a model server: timeouts, retries with exponential backoff, one clear error.

Shared by every client that talks HTTP (the ``openai`` planner, the ``openvla`` policy): a
refused connection, a timeout or a 5xx/429 answer is retried ``retries`` times, waiting
``backoff_s * 2**attempt`` between tries; a 4xx answer is not (the request will not get
better). What is left after the last try is a ``TransportError`` naming the URL, the attempts
and the last reason, which the caller turns into a recorded error (a plan or an episode),
never into a stopped run. ``check_reachable`` is the start-of-run health check.
"""

from __future__ import annotations

import json
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass, field

from bridgelang.core.errors import BackendUnavailable

RETRYABLE = (urllib.error.URLError, TimeoutError, ConnectionError, socket.timeout, OSError)


class TransportError(RuntimeError):
    """The server could not be reached or did not answer in time, after every retry."""


class HTTPStatusError(TransportError):
    """The server answered with a client error: retrying would not help."""

    def __init__(self, url: str, code: int, body: bytes):
        self.code, self.body = code, body
        super().__init__(f"HTTP {code} from {url}: {body[:300]!r}")


def check_url(url: str, what: str = "url") -> str:
    parsed = urllib.parse.urlparse(url)
    if parsed.scheme not in ("http", "https") or not parsed.netloc:
        raise ValueError(f"{what} must look like http://HOST:PORT, got {url!r}")
    return url.rstrip("/")


@dataclass
class HttpTransport:
    base_url: str
    timeout_s: float = 30.0
    retries: int = 3
    backoff_s: float = 0.5
    headers: dict = field(default_factory=dict)
    attempts: int = 0  # requests sent, retries included

    def __post_init__(self):
        self.base_url = check_url(self.base_url, "base_url")
        self.timeout_s, self.retries, self.backoff_s = float(self.timeout_s), int(self.retries), float(self.backoff_s)
        if self.timeout_s <= 0 or self.retries < 0 or self.backoff_s < 0:
            raise ValueError(f"need timeout_s > 0, retries >= 0, backoff_s >= 0; got {self.timeout_s}, "
                             f"{self.retries}, {self.backoff_s}")

    def url(self, path: str) -> str:
        return f"{self.base_url}/{path.lstrip('/')}"

    def post_json(self, path: str, body) -> object:
        """POST ``body`` (a JSON-able object, or already-encoded bytes) and decode the JSON answer."""
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        return json.loads(self.request("POST", path, data))

    def request(self, method: str, path: str, data: bytes | None = None) -> bytes:
        url, last = self.url(path), None
        for attempt in range(self.retries + 1):
            self.attempts += 1
            req = urllib.request.Request(url, data=data, method=method,
                                         headers={"Content-Type": "application/json", **self.headers})
            try:
                with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                    return resp.read()
            except urllib.error.HTTPError as exc:
                if exc.code < 500 and exc.code != 429:
                    raise HTTPStatusError(url, exc.code, exc.read()) from exc
                last = f"HTTP {exc.code}"
            except RETRYABLE as exc:
                last = describe(exc, self.timeout_s)
            if attempt < self.retries:
                time.sleep(self.backoff_s * 2 ** attempt)
        raise TransportError(f"{url} failed after {self.retries + 1} attempts: {last}")


def describe(exc: BaseException, timeout_s: float) -> str:
    reason = getattr(exc, "reason", exc)
    if isinstance(reason, (TimeoutError, socket.timeout)) or "timed out" in str(reason):
        return f"no answer within {timeout_s:g} s (timeout)"
    return f"{type(reason).__name__}: {reason}"


def check_reachable(base_url: str, path: str = "/health", timeout_s: float = 5.0, hint: str = "") -> dict:
    """Raise ``BackendUnavailable`` unless an HTTP server answers at ``base_url``; return its
    health answer when it is a JSON object (``serve-policy`` says what it serves), else ``{}``.

    Any HTTP answer counts (OpenVLA's own ``deploy.py`` has no health route and answers 404):
    the point is to fail a run at once when nothing listens there."""
    url = check_url(base_url) + path
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp:
            body = resp.read()
    except urllib.error.HTTPError:
        return {}
    except RETRYABLE as exc:
        raise BackendUnavailable(f"no server answers at {base_url} ({describe(exc, timeout_s)}){hint}") from None
    try:
        answer = json.loads(body)
    except ValueError:
        return {}
    return answer if isinstance(answer, dict) else {}
