"""Doors to the ecosystem: a Gymnasium environment (:mod:`quadnav.gym`) and MAVLink telemetry
logs (:mod:`quadnav.ecosystem.tlog`). See ``docs/ecosystem.md``.

Neither dependency is needed by the rest of quadnav: ``pip install 'quadnav[gym]'`` and
``pip install 'quadnav[mavlink]'``.
"""
