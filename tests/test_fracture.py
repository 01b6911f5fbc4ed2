"""Impact fragmentation of a brittle sphere (the default material, about 3,000 elements, at
the solver's own step) against the published picture, as `bench fracture` measures it.

Below the fragmentation threshold the sphere rebounds elastically (Carmona, Wittel, Kun &
Herrmann, PRE 77, 051302, 2008); above it the fragment masses follow n(m) ~ m^-tau with tau
between about 1.6 and 2.5: 2 - 1/D = 1.67 (Astrom, Linna, Timonen, Moller & Oddershede, PRE
70, 026104, 2004), 1.9-2.6 in experiments (Tillemans & Herrmann, Physica A 217, 261, 1995),
1 to 2.5 (Sator, Mechkov & Sausset, EPL 81, 44002, 2008), with few single-element chips.
"""
import math

from bench.fracture_cases import drop, sphere_world, tau_fit


def test_tau_fit_recovers_a_known_exponent():
    """The estimator on exact samples of P(s) ~ s^-2 over [2, 150]."""
    import numpy as np
    support = np.arange(2, 151)
    p = support ** -2.0
    sizes = np.random.default_rng(1).choice(support, size=4000, p=p / p.sum())
    tau, error, used = tau_fit(sizes)
    assert used == 4000 and abs(tau - 2.0) < 3 * error and error < 0.05


def test_sphere_rebounds_below_the_threshold_and_fragments_above_it(cpu):
    world = sphere_world()
    assert 2500 <= world.n_elements <= 3500
    gentle = drop(world, 0.5)
    print({k: gentle[k] for k in ("broken_share", "fragments", "largest_share", "rebound_ratio")})
    assert gentle["broken_share"] < 0.01, "a gentle impact damages the sphere"
    assert gentle["rebound_ratio"] > 0.5, "below the threshold the sphere must rebound elastically"
    hard = drop(world, 3.0)
    print({k: hard[k] for k in ("broken_share", "fragments", "largest_share", "single_share", "tau",
                                "tau_error", "tau_fragments")})
    assert hard["largest_share"] < 0.5, "above the threshold the sphere must fragment"
    assert math.isfinite(hard["tau"]) and 1.6 <= hard["tau"] <= 2.5, f"tau = {hard['tau']:.2f}"
    assert hard["single_share"] <= 0.15, f"single elements hold {100 * hard['single_share']:.0f}% of the mass"
