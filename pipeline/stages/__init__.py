"""Per-session stages (DESIGN.md §2): ingest, clock sync, marker cleaning, base frames,
segmentation. ``sync``, ``clean``, ``base`` and ``segment`` are pure functions (arrays in,
arrays and dataclasses out, no I/O); ``session`` wires them to the catalog. See
``docs/stages.md``."""
