"""The benchmark suite: scripts run as modules from the repository root (``python -m bench.<kind>.<name>``).

Kinds: ``micro`` (one component's speed, variants side by side), ``ab`` (this tree against git revisions),
``profile`` (where one step's time goes), ``peer`` (against other libraries and loops), ``learning`` (does it
learn: short training runs). ``common`` holds what they share (the one interleaved-timing loop, the workloads,
the git-revision loader); ``record`` and ``report`` keep the figures docs/RESULTS.md quotes. See bench/README.md.
"""
