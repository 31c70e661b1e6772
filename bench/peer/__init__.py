"""Peer comparisons: ours against other libraries and loops at equal work (OmniSafe in its own Python 3.10 venv,
TorchRL's Trainer), each side in its own process."""
