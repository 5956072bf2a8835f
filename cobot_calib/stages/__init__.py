"""The maths of the per-session stages (DESIGN.md §2), part of the functional core: clock sync,
marker cleaning, base frames, segmentation, and their one low-pass filter (``filters``). Pure
functions — arrays in, arrays and dataclasses out, no I/O, no pandas; the task layer
(:mod:`cobot_calib.tasks`) reads the recordings, calls them and writes ``processed/``. See
``docs/stages.md``."""
