"""A user's law, written to the documented interface in a module outside the package, runs in
the inner loop: loaded from a .py path, a module name, or an entry point."""
import textwrap

import pytest

from ulpes_common.paramspec import ParameterError
from ulpes_control.inner_loop import InnerLoopController
from ulpes_control.laws import ControlLaw, available_laws, load_laws
from ulpes_control.laws import base as laws_base

# A law that uses the auxiliary state, written exactly to ControlLaw's documented interface.
LAW = '''
import math
from ulpes_common.paramspec import ParamSpec
from ulpes_control.laws import ControlLaw, register_law


@register_law("{name}")
class AuxPd(ControlLaw):
    USES_AUXILIARY = True
    PARAMS = (ParamSpec("{name}.kp", 400.0, "stiffness", "1/s^2", 0.0, math.inf),
              ParamSpec("{name}.kd", 40.0, "damping", "1/s", 0.0, math.inf))
    calls = []

    def update(self, inputs):
        self._frozen = inputs
        return self.output(inputs, [self.torque_given_auxiliary(j, inputs.auxiliary[j])
                                    for j in range(self.joints)])

    def torque_given_auxiliary(self, joint, auxiliary, velocity_change=0.0):
        type(self).calls.append((joint, auxiliary, velocity_change))
        i = self._frozen
        e = i.exo_position[joint] - i.reference_position[joint]
        e_rate = i.exo_velocity[joint] - i.reference_velocity[joint] + velocity_change
        a = self.context.alpha
        return -(i.lumped_estimate[joint] - i.reference_acceleration[joint]
                 + self.params["{name}.kp"] * e
                 + self.params["{name}.kd"] * (e_rate - a * auxiliary)
                 ) / a
'''


@pytest.fixture(autouse=True)
def _restore_registry():
    """Each test's laws leave with it (other tests and the generated docs see the built-ins)."""
    registry, loaded = dict(laws_base._REGISTRY), dict(laws_base._loaded_modules)
    yield
    laws_base._REGISTRY.clear()
    laws_base._REGISTRY.update(registry)
    laws_base._loaded_modules.clear()
    laws_base._loaded_modules.update(loaded)


def _module(tmp_path, name):
    path = tmp_path / f"{name}_mod.py"
    path.write_text(LAW.format(name=name))
    return path


def _drive(controller, steps=200):
    """A saturating start: a far exoskeleton pose makes the law ask for more than the limit."""
    out = None
    for k in range(steps):
        out = controller.update(k * 1e-3, (0.5, 0.5), (0.0, 0.0), (0.0, 0.0), (0.0, 1.0),
                                (0.0, 0.0), (0.0, 0.0))
    return out


def test_base_interface_matches_the_inner_loops_call():
    import inspect
    base = inspect.signature(ControlLaw.torque_given_auxiliary)
    from ulpes_control.laws.uptac import Uptac
    assert list(base.parameters) == list(inspect.signature(Uptac.torque_given_auxiliary).parameters)


def test_a_law_from_a_file_outside_the_package_runs_in_the_inner_loop(tmp_path):
    path = _module(tmp_path, "user_aux_pd")
    ctrl = InnerLoopController({"laws.modules": [str(path)], "law": "user_aux_pd",
                                "user_aux_pd.kp": 900.0})
    assert "user_aux_pd" in available_laws()
    out = _drive(ctrl)
    assert out.law == "user_aux_pd"
    law_cls = type(ctrl.law)
    assert law_cls.calls and any(v != 0.0 for _, _, v in law_cls.calls)  # 3-argument calls
    assert all(abs(t) <= lim for t, lim in zip(out.torque_saturated, (20.0, 10.0), strict=True))


def test_a_law_module_by_name_on_the_python_path(tmp_path, monkeypatch):
    _module(tmp_path, "user_named_pd")
    monkeypatch.syspath_prepend(str(tmp_path))
    load_laws(["user_named_pd_mod"])
    assert "user_named_pd" in available_laws()


def test_a_law_from_an_entry_point(tmp_path, monkeypatch):
    _module(tmp_path, "user_ep_pd")
    dist = tmp_path / "user_ep_pd-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: user-ep-pd\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""\
        [ulpes_control.laws]
        user_ep_pd = user_ep_pd_mod
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(laws_base._loaded_entry_points, "done", False)
    load_laws()
    assert "user_ep_pd" in available_laws()


def test_a_module_that_cannot_be_imported_names_the_parameter(tmp_path):
    with pytest.raises(ParameterError) as err:
        load_laws([str(tmp_path / "missing.py")])
    assert err.value.name == "laws.modules" and "missing.py" in str(err.value)
    bad = tmp_path / "broken_law.py"
    bad.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ParameterError) as err:
        load_laws([str(bad)])
    assert "boom" in str(err.value)
