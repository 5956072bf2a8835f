"""The DAG: :mod:`pipeline.dag.graph` declares the tasks from the pipeline config,
:mod:`pipeline.dag.runner` runs them on dask with fingerprints and failure isolation, and
:mod:`pipeline.dag.run` is ``pipeline run`` as a library function."""
