# OPAL on the rover's computer (a 500 MHz board): the defaults, with one stereo matcher.
#   opal run CLIP --config configs/rover.yaml      (every key not here keeps its default)
#
# stereo.left_right: sgbm drops the right SGBM, which only feeds the WLS filter's left-right
# confidence; SGBM's own left-right check and the filter's depth-edge term from the left view
# stand in for it. Measured on 2026-12-18 (benchmarks/RESULTS.md, issue 27), against the defaults:
# - 1,077 million x86 instructions a frame instead of 1,486 (benchmarks/callgrind_frame.py), 113 ms
#   instead of 142 on one x86 core (benchmarks/bench_frame.py --threads 1); peak RSS 123 MB against
#   127 MB (/usr/bin/time -v opal run, 300 frames of two_rocks_in_line);
# - the frozen test split (at 584d67a): the same 19 unsafe frames, precision 0.820 (the same),
#   recall 0.783 (0.768), 17 false stops (the same);
# - the 8 named scenes, tracked: two phantoms more (fp 10, not 8); Middlebury's bad-2.0 0.081 (0.077).

stereo:
  left_right: sgbm
