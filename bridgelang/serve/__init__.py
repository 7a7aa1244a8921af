"""Servers that put a backend behind a standard protocol (serve-planner: OpenAI-compatible chat completions)."""
