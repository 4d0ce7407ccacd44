"""The example of ARCHITECTURE.md "Adding a contact term": a term defined outside the package registers
itself, is usable from a TOML study by its name (with a pair property it declares itself, set in
``[[pairs]]`` with a unit), gives its analytic force on a single contact and passes the conformance
checks of every registered term. A missing declaration is an error when the class is defined."""
import math
import os

import numpy as np
import pytest
import taichi as ti

import taichidem as td
from taichidem import models
from taichidem.app.config import load_config
from taichidem.materials import PairProperty
from taichidem.models import Term
from term_probe import TermProbe


# --- the how-to's example (ARCHITECTURE.md) -------------------------------------------------------------
@ti.data_oriented
class ToyAdhesion(Term):
    """Attraction F = k_a δ_max [N] while touching; k_a [N/m] the pair property toy_adhesion."""
    slot = "cohesion"
    name = "ToyAdhesion"
    pair_properties = (PairProperty("toy_adhesion", "N/m", "no mixing rule: 0 unless set_pair gives it",
                                    default=0.0),)
    history_size = 1
    history_parity = (1,)          # δ_max is the same seen from i and from j
    pair_symmetric = True          # reads only delta, touch, the table and its history
    applies_torque = False
    needs_rotation = False
    cohesive = True
    coefficient_names = ("k_a",)

    def coefficients(self, pair):
        return (pair["toy_adhesion"],)

    @ti.func
    def apply(self, c, h):
        o = ti.static(self.hoff)
        dmax = h[o]
        if c.touch:
            dmax = ti.max(dmax, c.delta)
            f = self.table[c.mi, c.mj, 0] * dmax
            c.fn -= f
            c.fn_off += f
            c.bond = 1
        else:
            dmax = 0.0
        if c.dt > 0:               # a report (dt = 0) leaves the history alone
            h[o] = dmax
        return c, h
# ---------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module", autouse=True)
def _back_to_f64():
    yield                                  # the f32 conformance check leaves the runtime in f32
    if td.runtime.precision() != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")


STUDY = {
    "study": {"seed": 1},
    "materials": {"steel": {"density": 7800, "youngs_modulus": "0.1 GPa", "poisson_ratio": 0.3,
                            "restitution": 0.5, "friction": 0.5}},
    "pairs": [{"a": "steel", "b": "steel", "toy_adhesion": "20 mN/m"}],
    "psd": {"type": "Monodisperse", "diameter": "40 um"},
    "model": {"normal": "NormalHertz", "damping": {"type": "DampingRestitution", "clip": False},
              "cohesion": "ToyAdhesion"},
    "scene": {"builder": "box", "size": ["0.2 mm", "0.2 mm", "0.3 mm"], "fill_height": "0.1 mm",
              "volume_fraction": 0.2, "material": "steel", "gravity": [0.0, 0.0, -9.81]},
    "run": {"steps": 5},
}


def test_the_howto_example_is_this_class():
    import inspect
    doc = open(os.path.join(os.path.dirname(__file__), "..", "ARCHITECTURE.md"), encoding="utf-8").read()
    assert inspect.getsource(ToyAdhesion) in doc


def test_registered_by_name():
    assert models.registered_terms("cohesion")["ToyAdhesion"] is ToyAdhesion
    assert models.term_class("ToyAdhesion") is ToyAdhesion
    assert ToyAdhesion.requires == ("toy_adhesion",)


def test_toml_names_come_from_the_registry():
    from taichidem.app.config import ConfigError
    bad = {**STUDY, "model": {**STUDY["model"], "cohesion": "ToyAdhesoin"}}
    with pytest.raises(ConfigError, match=r"model.cohesion\[0\].type: 'ToyAdhesoin' is not a cohesion term "
                                          r"\(did you mean 'ToyAdhesion'\?\)"):
        load_config(bad)
    wrong_slot = {**STUDY, "model": {**STUDY["model"], "tangential": "ToyAdhesion"}}
    with pytest.raises(ConfigError, match=r"model.tangential.type: 'ToyAdhesion' is not a tangential term"):
        load_config(wrong_slot)


def test_toml_study_runs_with_the_toy_term():
    study = load_config(STUDY)
    assert [t.name for t in study.model.cohesion] == ["ToyAdhesion"]
    assert study.config["pairs"][0]["toy_adhesion"] == 0.02          # "20 mN/m" in N/m
    sim = study.build(outputs=False)
    sim.run(study.steps)
    term = sim.model.cohesion[0]
    assert term.table.to_numpy()[0, 0, 0] == 0.02                    # the TOML value is the table row
    snap = sim.snapshot()
    assert snap["step"] == study.steps and np.isfinite(snap["position"]).all()


def test_toy_force_is_hertz_minus_k_delta_max():
    study = load_config(STUDY)
    sc = study.scene()
    p = TermProbe(study.model, sc)
    E = study.materials["steel"].youngs_modulus / (2 * (1 - 0.3 ** 2))     # E* of two equal materials
    Rs, k = 1e-5, 0.02
    for d, dmax in ((1e-7, 1e-7), (2e-7, 2e-7), (1e-7, 2e-7)):
        out = p(d, Rs, dt=1e-9)
        hertz = 4.0 / 3.0 * E * math.sqrt(Rs) * d ** 1.5
        # float64 throughout: the only rounding is in the few operations of the two laws
        assert out["fn"] == pytest.approx(hertz - k * dmax, rel=1e-12)
        assert out["fn_off"] == pytest.approx(k * dmax, rel=1e-12)
    out = p(-1e-8, Rs, dt=1e-9)                 # separated: no force, history cleared
    assert out["fn"] == 0.0 and p.history[0] == 0.0


@pytest.mark.parametrize("k", range(len(ToyAdhesion.examples())))
def test_toy_term_passes_the_conformance_checks(k):
    import test_term_conformance as conf
    conf.test_term_f64(ToyAdhesion, k)
    conf.test_term_f32_matches_f64(ToyAdhesion, k, batch=False)


def test_a_missing_declaration_is_an_error_at_class_definition():
    with pytest.raises(TypeError, match=r"missing declaration pair_symmetric"):
        class Forgetful(Term):                  # noqa: F841 - the class statement is the test
            slot = "cohesion"
            name = "Forgetful"
            pair_properties = ()
            history_size = 0
            history_parity = ()
            applies_torque = False
            needs_rotation = False
            cohesive = True

            def apply(self, c, h):
                return c, h
    assert "Forgetful" not in models.registered_terms()
    with pytest.raises(TypeError, match=r"history_parity=\(1,\) must be a tuple of 3 entries"):
        class BadParity(Term):                  # noqa: F841
            slot = "tangential"
            name = "BadParity"
            pair_properties = ("friction",)
            history_size = 3
            history_parity = (1,)
            pair_symmetric = True
            applies_torque = False
            needs_rotation = True
            cohesive = False

            def apply(self, c, h):
                return c, h
    with pytest.raises(TypeError, match=r"missing declaration exponent"):
        class NoExponent(Term):                 # noqa: F841 - a normal term must say its force exponent
            slot = "normal"
            name = "NoExponent"
            pair_properties = ("effective_modulus",)
            history_size = 0
            history_parity = ()
            pair_symmetric = True
            applies_torque = False
            needs_rotation = False
            cohesive = False

            def apply(self, c, h):
                return c, h
    with pytest.raises(TypeError, match=r"name='NormalHertz' is taken"):
        class Impostor(models.NormalHertz):     # noqa: F841 - a subclass must choose its own name
            pass


def test_model_list_layout_follows_the_declarations():
    hm = models.ContactModel(normal=models.NormalHertz(), cohesion=ToyAdhesion())
    assert hm.pair_symmetric and hm.history_parity() == (1,)
    rt = models.ContactModel(normal=models.NormalHertz(), cohesion=ToyAdhesion(),
                             rolling=models.RollingConstantTorque())
    assert not rt.pair_symmetric               # one term evaluated from both sides: the whole model is
    assert rt.once_per_pair                    # ... but its torque per side, in one visit: the half list
