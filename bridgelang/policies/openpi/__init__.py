"""openpi policy servers over websocket (``client``: the bench's policy; ``websocket``: the
connection, with timeouts openpi-client lacks)."""
