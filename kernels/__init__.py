"""Warp kernels of warpmill: contact law, neighbour search, contacts, integration."""
