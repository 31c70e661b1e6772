"""The paper's planar constrained-optimisation benchmark (Sec. 5.1): Lag vs PID-Lag vs H-Lag.

    python -m hcrl_torchrl.cli.planar [seeds=100] [output_dir=outputs/planar] [protocol.rho0=0.9]

Writes <output_dir>/results.json, results.md (beside the paper's Table 1), trajectories.png (Fig. 3) and
distance.png.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from hcrl_torchrl.planar import ALL_PROBLEMS, Protocol, markdown_table, run_benchmark
from hcrl_torchrl.planar.plots import plot_distance, plot_trajectories


def _json_ready(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    return obj


@hydra.main(config_path="../conf", config_name="planar", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # check everything before any work: bad input fails here, and nothing written before is replaced
    unknown = [p for p in cfg.problems if p not in ALL_PROBLEMS]
    if unknown:
        raise ValueError(f"unknown problems {unknown}; available: {sorted(ALL_PROBLEMS)}")
    protocol = Protocol.from_dict(OmegaConf.to_container(cfg.protocol, resolve=True))
    if not isinstance(cfg.seeds, int) or cfg.seeds < 1:
        raise ValueError(f"seeds (the number of starting points) must be an integer >= 1, got {cfg.seeds!r}")
    out = Path(cfg.output_dir)
    if (out / "results.json").exists() and not cfg.overwrite:
        raise FileExistsError(f"{out / 'results.json'} exists; pass overwrite=true or another output_dir")
    out.mkdir(parents=True, exist_ok=True)

    bench = run_benchmark(protocol, n_starts=cfg.seeds, seed=cfg.seed, problems=tuple(cfg.problems),
                          certify_starts_per_axis=cfg.certify_starts_per_axis)
    record = {"optima": bench["optima"], "results": bench["results"],
              "protocol": protocol.as_dict(), "seeds": cfg.seeds, "seed": cfg.seed}
    (out / "results.json").write_text(json.dumps(_json_ready(record), indent=2))
    table = markdown_table(bench["results"], bench["optima"], cfg.seeds)
    (out / "results.md").write_text(table)
    if cfg.plots:
        plot_trajectories(bench, out / "trajectories.png", box=protocol.box)
        plot_distance(bench, out / "distance.png")
    print(table)
    print(f"wrote {out / 'results.json'}")


if __name__ == "__main__":
    main()
