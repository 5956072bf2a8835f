"""The DAG's nodes (DESIGN.md §2): functions of a config slice and their inputs, declared by
:mod:`cobot_calib.dag.graph` — session ingest and mocap stages (:mod:`.sessions`, :mod:`.mocap`),
the method registry (:mod:`.methods`), identification (:mod:`.identify`), validation
(:mod:`.validate`), the model record (:mod:`.records`) and the run's scope (:mod:`.scope`)."""
