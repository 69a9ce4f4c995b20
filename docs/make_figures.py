"""Regenerate the figures in docs/ from the bundled configs.

``docs/amplitude_vs_velocity.png`` is the paper's Fig. 4/5: the shimmy amplitude of the nose
gear (``configs/nose_gear.toml``: three dampers, C_d = 1134, 2268 and 4536, by multiple
scales, harmonic balance and time-domain integration) against taxi velocity, in degrees and
in/s. Run from anywhere:

    python docs/make_figures.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from shimmy_cli.models.build import load_model
from shimmy_cli.plotting import plot_amplitudes
from shimmy_cli.studies.sweep import default_workers, plan_sweep, run_sweep

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent


def amplitude_vs_velocity(out: Path = DOCS / "amplitude_vs_velocity.png") -> Path:
    """Sweep the paper's nose gear and plot amplitude against V (the paper's Fig. 4/5)."""
    config_path = ROOT / "configs" / "nose_gear.toml"
    cfg, model = load_model(config_path)
    plan = plan_sweep(cfg, model, source=str(config_path))
    frame = run_sweep(model, plan, workers=default_workers())
    metadata = {"config": cfg.model_dump(mode="json"), "methods": list(plan.methods)}
    return plot_amplitudes(frame, out, metadata=metadata, degrees=True, length_unit="in")


def main() -> int:
    for path in (amplitude_vs_velocity(),):
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
