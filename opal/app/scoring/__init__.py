"""Scoring a run against the truth, all in one place.

matching: which true rocks count and the per-frame matching of boxes (thesis 3.5) · detection:
the per-frame detector alone on clips (benchmarks/eval_detector.py) · analysis: a run's reports
(opal analyze, opal batch); html_report: its summary and report.html · tracks: CLEAR/Identity/HOTA
through TrackEval · demo: opal demo's
table. The distance and height bands are those of bands.py.
"""
