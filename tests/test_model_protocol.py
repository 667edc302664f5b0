"""The model protocol (`jaxdamper.models.base`) and the one registry of models by name
(`jaxdamper.models.registry`): every model implements its family, a model that misses a
method cannot be built, and every damper model is reachable by name from `simulate`, sweeps,
the batch engine (fits, dyno, designs) and the hosts."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import jaxdamper as jd
from jaxdamper.models import base, registry
from jaxdamper.models.coupling import AbstractHost


@pytest.mark.parametrize("name", registry.DAMPER_MODELS)
def test_every_registered_model_implements_its_family(name):
    m = registry.damper_model(name)
    assert isinstance(m, base.AbstractDamperModel)
    assert m.name == name
    assert isinstance(m, base.AbstractPrescribedDamper) == (name in registry.ODE_MODELS)
    # the seats index the damper's own states (the last state is the input's work)
    assert all(0 <= i < m.n_state - 1 for seat in m.seats for i in seat)


def test_hosts_and_the_dimensionless_model_are_models():
    from jaxdamper.hosts import DropTest, Storey
    from jaxdamper.vehicle.quarter_car import quarter_car

    for host in (quarter_car("full"), DropTest(damper=registry.ode_model("full")),
                 Storey(damper=registry.ode_model("valve-flow"))):
        assert isinstance(host, AbstractHost) and isinstance(host, base.AbstractModel)
        # the damper's seats, shifted past the host's own states
        assert host.seats == tuple((host.N_HOST + x, host.N_HOST + v)
                                   for x, v in host.damper.seats)
    assert isinstance(jd.DimensionlessFullModel(), base.AbstractModel)


def test_a_model_that_misses_part_of_the_protocol_cannot_be_built():
    class NoForce(base.AbstractPrescribedDamper):
        name = "no-force"
        n_state = 2
        seats = ()
        columns = ("t", "force")

        def make_args(self, params, drive):
            return None

        def damper_rhs(self, t, sd, args, kin):
            return sd

        def valve_lifts(self, sd, args):
            return ()

        def outputs(self, t, s, args):
            return {}

    with pytest.raises(TypeError, match="damper_force"):
        NoForce()


def test_unknown_names_are_refused_with_the_allowed_ones():
    with pytest.raises(ValueError, match="quasi-static-valve"):
        registry.damper_model("nope")
    with pytest.raises(ValueError, match="allowed are full, compressible"):
        registry.ode_model("backlash")
    with pytest.raises(ValueError, match="quasi-static-valve model only"):
        registry.damper_model("full", friction="dahl")


def test_the_quasi_static_valve_is_reachable_by_name_everywhere():
    from jaxdamper.batch import model_for
    from jaxdamper.cli._dyno import DYNO_MODELS
    from jaxdamper.sweep.config import SweepConfig
    from jaxdamper.vehicle.quarter_car import quarter_car

    name = "quasi-static-valve"
    assert name in jd.MODELS and name in DYNO_MODELS
    assert SweepConfig.from_dict(dict(model=name, grid={"d": {"values": [4e-4]}})).model == name
    p = jd.Params().with_rebound_valve()
    assert model_for(name, p).separate_valves  # a rebound valve: separate valves, as for full
    assert quarter_car(name).damper.name == name


def test_simulate_by_name_reaches_the_quasi_static_balance():
    """`simulate(model="quasi-static-valve")` on a slow sine against the algebraic balance it
    must reach (independent of the integration: a root find): the chambers' relaxation time
    βV/(∂Q/∂z) is far below the period, so at t = T (ẏ = aω, ÿ = 0) the flow A·ẏ passes the
    orifice and the open valve at one pressure, A·ẏ = Q_o(z) + Q_v(z), and F = A·z."""
    from jaxdamper.models.flow import valve_flow, valve_R
    from jaxdamper.models.terms import orifice_flow_by_sign

    a, omega = 0.01, 2 * math.pi * 1.0
    p = jd.Params()
    model = registry.ode_model("quasi-static-valve")
    run = jd.simulate(p, jd.sine(a, omega), model="quasi-static-valve", t_end=2 * math.pi / omega,
                      n_save=3, rtol=1e-9, atol=1e-11)
    assert run.status == 0
    args = model.make_args(p, jd.sine(a, omega))

    def net_flow(z):
        lifts = model.lifts(z, p)
        R = sum(valve_R(v, x, p.rho) for v, x in lifts)
        return float(orifice_flow_by_sign(z, args) + valve_flow(z, R)) - float(p.A) * a * omega

    z_ref = brentq(net_flow, 0.0, 1e8, xtol=1e-6, rtol=1e-13)
    assert z_ref > float(p.valve.k * p.valve.x_pre / p.valve.A_v)  # the valve is open there
    np.testing.assert_allclose(run["force"][-1], float(p.A) * z_ref, rtol=1e-5)

