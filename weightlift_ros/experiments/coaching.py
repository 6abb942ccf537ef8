"""The coaching via points of Figure 5 (degrees), fixed before `weightlift experiment fig5` runs.

EXTRA_VIA_POINT_DEG - a via point before the standard one that sends the arm counterclockwise
first (q1 > 0, to the right, elbow and wrist folded clockwise to clear the support structure).
Chosen by a pilot, before the experiment and on other seeds (500-507): 8 runs each of five
candidates; (45, -90, -60) lifted the most on average (5.8 kg; docs/results.md).

REVERSAL_VIA_POINTS_DEG - the configurations at t = 0.40 s and 0.80 s of the 10.25 kg reversal
solution that `weightlift experiment reversal --runs 50` found (condition noise+large-sigma, run 1,
seed 30002; results/reversal/reversal_solution.json). `fig5 --reversal FILE` takes them from
another solution file instead.
"""

EXTRA_VIA_POINT_DEG = (45.0, -90.0, -60.0)
REVERSAL_VIA_POINTS_DEG = ((-71.089, 133.803, -64.534), (-205.987, 134.129, 81.513))
