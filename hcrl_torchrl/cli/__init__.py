"""The training scripts as modules of the installed package: ``python -m hcrl_torchrl.cli.<script>`` (or the
console scripts ``hcrl-dsac-hlag``, ``hcrl-ppo-hlag``, ``hcrl-campaign``, ``hcrl-report``, ``hcrl-random-baseline``,
``hcrl-planar``) run from a wheel, with the configs shipped in ``hcrl_torchrl/conf`` (the repository's ``conf/``).
``sota-implementations/<script>.py`` in a source checkout call the same ``main``."""
