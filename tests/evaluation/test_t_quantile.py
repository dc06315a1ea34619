"""The Student-t critical value comes from scipy.stats.t and agrees with the package's former
closed-form implementation (Abramowitz & Stegun 26.7.3-4 bisection up to df = 1000, the
Cornish-Fisher expansion above), whose values are pinned here."""

from __future__ import annotations

import math

import pytest

from cil_torchrl.evaluation import mean_ci95, t_critical_value

#: (df, confidence) -> t_critical_value of the former implementation (commit c4cfc8e)
FORMER = {
    (1, 0.9): 6.313751514675041,
    (2, 0.9): 2.919985580353726,
    (3, 0.9): 2.353363434801822,
    (4, 0.9): 2.13184678632665,
    (5, 0.9): 2.015048373333023,
    (9, 0.9): 1.8331129326562365,
    (19, 0.9): 1.7291328115213704,
    (49, 0.9): 1.6765508926168557,
    (99, 0.9): 1.660391156016995,
    (999, 0.9): 1.6463803454275436,
    (1000, 0.9): 1.6463788172854328,
    (1001, 0.9): 1.6463772921990347,
    (5000, 0.9): 1.6451584375969694,
    (1000000, 0.9): 1.6448551507220392,
    (1, 0.95): 12.706204736174696,
    (2, 0.95): 4.302652729749458,
    (3, 0.95): 3.182446305283707,
    (4, 0.95): 2.776445105197791,
    (5, 0.95): 2.570581835636314,
    (9, 0.95): 2.2621571627982044,
    (19, 0.95): 2.093024054408309,
    (49, 0.95): 2.00957523712924,
    (99, 0.95): 1.9842169515864243,
    (999, 0.95): 1.9623414611335201,
    (1000, 0.95): 1.9623390808263348,
    (1001, 0.95): 1.9623367052792953,
    (5000, 0.95): 1.9604385517065048,
    (1000000, 0.95): 1.9599663568141064,
    (1, 0.99): 63.6567411628717,
    (2, 0.99): 9.924843200918268,
    (3, 0.99): 5.8409093097333225,
    (4, 0.99): 4.604094871349981,
    (5, 0.99): 4.032142983555212,
    (9, 0.99): 3.249835541592109,
    (19, 0.99): 2.860934606464969,
    (49, 0.99): 2.67995197363155,
    (99, 0.99): 2.626405457280828,
    (999, 0.99): 2.580759637267607,
    (1000, 0.99): 2.580754698065923,
    (1001, 0.99): 2.5807497687385093,
    (5000, 0.99): 2.576812966556261,
    (1000000, 0.99): 2.5758342201053335,
}


@pytest.mark.parametrize(("df", "confidence"), sorted(FORMER))
def test_agrees_with_the_former_implementation(df, confidence):
    assert t_critical_value(df, confidence) == pytest.approx(FORMER[df, confidence], rel=1e-11)


def test_known_table_values():
    assert round(t_critical_value(1), 4) == round(math.tan(0.475 * math.pi), 4) == 12.7062
    assert round(t_critical_value(9), 4) == 2.2622
    assert round(t_critical_value(10**6), 4) == 1.96


def test_the_interval_uses_it():
    stats = mean_ci95([1.0, 2.0, 3.0])
    assert stats["half_width"] == pytest.approx(t_critical_value(2) / math.sqrt(3), rel=1e-15)


@pytest.mark.parametrize(("df", "confidence"), [(0, 0.95), (True, 0.95), (2.0, 0.95), (3, 1.0)])
def test_bad_arguments_are_refused(df, confidence):
    with pytest.raises(ValueError):
        t_critical_value(df, confidence)
