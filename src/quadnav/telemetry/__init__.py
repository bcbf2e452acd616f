"""Telemetry that autopilot tools open: a run as a MAVLink telemetry log
(:mod:`quadnav.telemetry.tlog`, ``SimulationResult.to_tlog``, ``quadnav run --tlog``), with
the local frame placed on the globe (:mod:`quadnav.telemetry.geodesy`). Needs
``pip install 'quadnav[mavlink]'``; see ``docs/ecosystem.md``.
"""
