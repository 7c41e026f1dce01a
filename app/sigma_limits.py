"""The ranges of the instrument sigmas and relative weights (no imports: read by the CLI's
option checks and by the instruments file)."""

SIGMA_LIMITS = {"offset": (1e-9, 1e6, "mm"), "ppm": (1e-6, 1e6, "ppm"),
                "angle": (1e-6, 1296000.0, "arc seconds"), "weight": (1e-6, 1e6, "")}
"""The instrument sigmas and relative weights volmap takes (session 10; the ``--sigma-*`` and
``--*-weight`` flags, app/cli/options.sigma_in_range, and app/instruments.py), each 0 where 0 means
something (an offset or ppm part of none, angles weighed out) or in [lo, hi): 1 pm … 1 km (the
length rule of app/cells.py and the plan's sigma_offset_mm), 1e-6 ppm … a 1-sigma as large as
the range (the plan's sigma_ppm), 1e-6 arc second … a full turn, a weight of a millionth to a
million. Beyond them the weights 1/σ² overflow or vanish (``--sigma-offset 1e308`` printed
numpy's RuntimeWarnings and a misleading refusal, ``--sigma-angle 1e-320`` a
ZeroDivisionError traceback)."""
