"""shimmy: landing-gear wheel shimmy by the asymptotic method of Gordon & Merchant.

The pipeline is config -> model (matrices ``M, K0, K1, d``) -> solver -> result:

>>> from shimmy_cli.io.config import load_config
>>> from shimmy_cli.models.build import build_model
>>> from shimmy_cli.solvers.linear import critical_speeds
>>> cfg = load_config("configs/nose_gear.toml")            # doctest: +SKIP
>>> model = build_model(cfg.model)                          # doctest: +SKIP
>>> [round(c.V0, 2) for c in critical_speeds(model, (1.0, 1e4))]  # doctest: +SKIP
[196.26, 5948.28]

Heavy modules (numpy, scipy) are imported by the submodules, not here, so that
``shimmy --version`` starts fast.
"""

__version__ = "0.2.0"
