"""Viewers of warpmill (live viser viewer, headless renderer): see issue 4."""
