"""OpenVLA: the ``/act`` client, the in-process loader, and the image preprocessing both share."""
