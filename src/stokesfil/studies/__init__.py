"""Studies built on the public API (``studies.seed``: the seed-paper reproduction)."""
