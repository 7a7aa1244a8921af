"""vla-eval model servers over websocket (allenai's evaluation harness, PyPI ``vla-eval``):
``client``, the bench's policy; ``hello``, what the server's hello asks and what is done with
it; ``wire``, the connection and the observation vla-eval's LIBERO adapter sends."""
