"""Monte Carlo campaigns: many runs of a scenario over a grid of overrides and seeds.

``spec`` reads and validates campaign files, ``engine`` runs them on Dask (a local cluster or
an existing one; ``tls`` secures the connection to it), ``storage`` keeps the results as
incremental Parquet with resume, ``report`` turns them into percentile tables and figures, and
``cli`` adds ``quadnav campaign`` and ``quadnav campaign-report``. See ``docs/campaigns.md``.

Typical use::

    from quadnav.campaigns import load_campaign, run_campaign, write_report
    c = load_campaign("outage-duration")
    run_campaign(c, "out/outage")
    write_report("out/outage")

On a cluster secured with TLS::

    from quadnav.campaigns import tls_security
    sec = tls_security("ca.pem", "client.pem", "client.key")
    run_campaign(c, "out/outage", scheduler="tls://head-node:8786", security=sec)
"""

from .spec import (
    METRICS,
    Campaign,
    CampaignError,
    GridPoint,
    builtin_campaigns,
    campaign_from_dict,
    load_campaign,
    run_seed,
)

__all__ = [
    "METRICS",
    "Campaign",
    "CampaignError",
    "CampaignRun",
    "GridPoint",
    "builtin_campaigns",
    "campaign_from_dict",
    "load_campaign",
    "read_runs",
    "run_campaign",
    "run_seed",
    "tls_security",
    "write_report",
]


def __getattr__(name: str):
    # The engine, storage and report import Dask, pyarrow and matplotlib: load them on use.
    if name == "tls_security":
        from .tls import tls_security

        return tls_security
    if name in ("run_campaign", "CampaignRun"):
        from . import engine

        return getattr(engine, name)
    if name == "read_runs":
        from .storage import read_runs

        return read_runs
    if name == "write_report":
        from .report import write_report

        return write_report
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
