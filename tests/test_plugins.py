"""Plugin discovery and lookup: built-ins through entry points, third parties the same way."""
import types

import pytest

from framework.plugins import Registry, UnknownPlugin, default_registry, hookimpl


def test_builtins_come_from_entry_points():
    reg = default_registry()
    assert "frictionless" in reg.names("contact_law")
    assert "fire" in reg.names("minimizer")
    assert "jamming" in reg.names("enumerator")
    assert "jamming_ensemble" in {k.name for k in reg.experiment_kinds()}


def test_unknown_plugin_lists_what_exists():
    with pytest.raises(UnknownPlugin) as exc:
        default_registry().get("minimizer", "newton")
    assert "fire" in str(exc.value) and "newton" in str(exc.value)


def _third_party_module():
    from plugins.contact_laws.frictionless import Frictionless

    class Softer(Frictionless):
        """A user's law: the frictionless spring at half the stiffness."""
        name = "softer"

    mod = types.ModuleType("third_party_law")

    @hookimpl
    def families_plugins():
        return [Softer]

    mod.families_plugins = families_plugins
    return mod, Softer


def test_a_third_party_module_registers_like_a_builtin():
    mod, Softer = _third_party_module()
    reg = Registry(modules=[mod])
    assert reg.get("contact_law", "softer") is Softer
    assert "frictionless" in reg.names("contact_law")


def test_two_plugins_with_one_name_are_refused():
    from plugins.contact_laws.frictionless import Frictionless

    class Clash(Frictionless):
        name = "frictionless"

    mod = types.ModuleType("clash")
    mod.families_plugins = hookimpl(lambda: [Clash])
    with pytest.raises(TypeError, match="two contact_law plugins"):
        Registry(modules=[mod])


def test_params_reject_unknown_keys():
    from plugins.minimizers.fire import Fire

    with pytest.raises(Exception, match="dt"):
        Fire({"dt": 0.1})
    assert Fire({"dt0": 0.02}).params.dt0 == 0.02
