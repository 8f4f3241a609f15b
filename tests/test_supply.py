"""The spin-up controller on synthetic transport responses (the coupled behaviour is
exercised by the run tests on the real engine)."""

from coupling.driver.supply import SupplyController


def drive(controller, response, n0, windows=60, dt=0.01):
    n, t = n0, 0.0
    while not controller.frozen and windows:
        for _ in range(int(round(controller.window / dt))):
            t += dt
            change = controller.observe(response(n), n, dt, t)
            n += change
            if controller.frozen:
                break
        windows -= 1
    return n


def test_proportional_transport_converges_to_the_target():
    c = SupplyController(target=5e-4, tolerance=0.05, window=0.1, max_time=100.0, min_time=0.5)
    n = drive(c, lambda n: 4e-6 * n, n0=40)
    assert c.converged and not c.capacity_limited
    assert abs(4e-6 * n / 5e-4 - 1) <= 0.05


def test_transport_capacity_is_detected_and_the_best_count_kept():
    # transport rises to a maximum of 4e-4 at 100 grains, then falls (grains deposit)
    def response(n):
        return 4e-4 * (1 - ((n - 100) / 100) ** 2) if n < 200 else 0.0

    c = SupplyController(target=5e-4, tolerance=0.05, window=0.1, max_time=100.0, min_time=0.0,
                         detect_capacity=True)
    n = drive(c, response, n0=60)
    assert c.capacity_limited and c.frozen and not c.converged
    assert 80 <= n <= 125


def test_max_grains_caps_the_count():
    c = SupplyController(target=5e-4, tolerance=0.05, window=0.1, max_time=100.0, max_grains=50)
    n = drive(c, lambda n: 1e-6 * n, n0=10)
    assert n <= 50 and c.capacity_limited
