"""What the servers publish in ``/openapi.json``: the request bodies they read and the shapes of
their answers, so a client (or a schema fuzzer, tests/test_serve_fuzz.py) knows what to send.

The handlers read the raw body and check it themselves: a malformed request is answered in the
protocol's own way (OpenAI's error for the planner, deploy.py's ``"error"`` for ``/act``), never
with FastAPI's 422. These schemas describe what is accepted; they do not enforce it.
"""

from __future__ import annotations

OPENAI_ERROR = {
    "type": "object", "required": ["error"], "additionalProperties": False,
    "properties": {"error": {
        "type": "object", "required": ["message", "type", "param", "code"], "additionalProperties": False,
        "properties": {"message": {"type": "string", "minLength": 1}, "type": {"type": "string"},
                       "param": {"type": ["string", "null"]}, "code": {"type": ["string", "null"]}}}},
}
HEALTH_DOWN = {"type": "object", "required": ["status", "error"],
               "properties": {"status": {"type": "string"}, "error": {"type": "string"}}}
FASTAPI_ERROR = {"type": "object", "required": ["detail"]}  # FastAPI's own 404 / 405 on /act's server

CHAT_ERRORS = {400: "a malformed request (param names the field), or one the backend cannot take",
               404: "an unknown model", 413: "a body over the server's limit", 429: "too many requests waiting",
               500: "the backend failed on a request it accepted", 503: "the model is loading or failed to load"}
HEALTH_ERRORS = {503: "the model is loading or failed to load"}

_TEXT_PART = {"type": "object", "required": ["type", "text"],
              "properties": {"type": {"const": "text"}, "text": {"type": "string"}}}
_IMAGE_PART = {"type": "object", "required": ["type", "image_url"],
               "properties": {"type": {"const": "image_url"},
                              "image_url": {"type": "object", "required": ["url"],
                                            "properties": {"url": {"type": "string",
                                                                   "pattern": "^data:image/(png|jpeg);base64,"}}}}}
_MESSAGE = {"type": "object", "required": ["role", "content"],
            "properties": {"role": {"enum": ["system", "user", "assistant"]},
                           "content": {"anyOf": [{"type": "string"},
                                                 {"type": "array", "items": {"anyOf": [_TEXT_PART, _IMAGE_PART]}}]}}}
_TOKENS = {"type": ["integer", "null"], "minimum": 1}


def chat_request(model_name: str) -> dict:
    """The part of OpenAI's chat completion request that ``serve-planner`` reads; the last user
    message holds the task (its ``Task:`` line, or all its text) and, for an image planner, the frame."""
    schema = {
        "type": "object", "required": ["model", "messages"],
        "properties": {
            "model": {"enum": [model_name]},
            "messages": {"type": "array", "minItems": 1, "items": _MESSAGE},
            "max_tokens": _TOKENS, "max_completion_tokens": _TOKENS,
            "temperature": {"type": "number", "minimum": 0, "maximum": 2},
            "seed": {"type": ["integer", "null"], "minimum": -2**63, "maximum": 2**63 - 1},
            "stop": {"anyOf": [{"type": "string", "minLength": 1}, {"type": "null"},
                               {"type": "array", "maxItems": 4, "items": {"type": "string", "minLength": 1}}]},
            "stream": {"type": ["boolean", "null"]},
            "stream_options": {"type": ["object", "null"], "properties": {"include_usage": {"type": "boolean"}}},
            "n": {"enum": [1, None]},
        },
    }
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


_JSON_NUMPY = {"type": "object", "required": ["__numpy__", "dtype", "shape"],
               "properties": {"__numpy__": {"type": "string", "description": "the array's bytes, base64"},
                              "dtype": {"type": "string", "examples": ["|u1"]},
                              "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}, "maxItems": 4}}}
_ACT_PAYLOAD = {"type": "object", "required": ["image", "instruction"],
                "properties": {"image": _JSON_NUMPY, "instruction": {"type": "string"},
                               "unnorm_key": {"type": ["string", "null"]}}}


def act_request() -> dict:
    """OpenVLA deploy.py's ``/act`` body: the payload in json-numpy, or ``{"encoded": that JSON}``."""
    schema = {"anyOf": [_ACT_PAYLOAD, {"type": "object", "required": ["encoded"], "additionalProperties": False,
                                       "properties": {"encoded": {"type": "string"}}}]}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


ACT_ANSWER = {"description": "the action in json-numpy (a JSON string of it for an encoded request), or the string "
                             '"error" when the request or the model failed (the traceback is in the server\'s log)',
              "content": {"application/json": {"schema": {"anyOf": [_JSON_NUMPY, {"type": "string"}]}}}}


def responses(codes: dict[int, str], error: dict = HEALTH_DOWN) -> dict:
    return {code: {"description": text, "content": {"application/json": {"schema": error}}}
            for code, text in codes.items()}
