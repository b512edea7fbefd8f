"""The One Euro filter against its defining behaviour."""

import numpy as np

from tracking import OneEuroFilter, OneEuroParams


def test_constant_input_passes_unchanged():
    f = OneEuroFilter()
    x = np.array([[10.0, 20.0], [30.0, 40.0]])
    for k in range(30):
        out = f(x, k / 30)
    np.testing.assert_allclose(out, x)


def test_at_rest_it_is_a_first_order_low_pass_at_min_cutoff():
    # beta = 0: a plain exponential smoother with alpha = 1 / (1 + tau/dt), tau = 1/(2 pi fc).
    fc, dt = 2.0, 1 / 30
    f = OneEuroFilter(OneEuroParams(min_cutoff=fc, beta=0.0))
    f(np.zeros(1), 0.0)
    out = f(np.ones(1), dt)
    alpha = 1 / (1 + 1 / (2 * np.pi * fc) / dt)
    np.testing.assert_allclose(out, [alpha])


def test_speed_raises_the_cutoff():
    # On a fast ramp, a large beta tracks closely; beta = 0 lags behind.
    t = np.arange(60) / 30
    ramp = 300.0 * t  # 300 px/s, face size 100 px: 3 face sizes a second
    lag = {}
    for beta in (0.0, 10.0):
        f = OneEuroFilter(OneEuroParams(min_cutoff=1.0, beta=beta))
        out = np.array([f(np.array([v]), ti, scale=100.0)[0] for v, ti in zip(ramp, t)])
        lag[beta] = (ramp - out)[-1]
    assert lag[10.0] < 0.2 * lag[0.0]
    assert lag[10.0] < 10.0  # under a third of a frame's motion at 30 fps
