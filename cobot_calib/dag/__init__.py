"""The DAG: :mod:`cobot_calib.dag.graph` declares the tasks from the pipeline config,
:mod:`cobot_calib.dag.runner` runs them on dask with fingerprints and failure isolation, and
:mod:`cobot_calib.dag.run` is ``pipeline run`` as a library function."""
