"""The synthetic lunar scene and clip generator, with exact ground truth (``opal synth``).

This is a tool, not part of the per-frame path: it may use ``mapping`` (frames, zones) so the
truth judges zones by the same rule as the report.
"""
