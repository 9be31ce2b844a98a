"""The method registry and its plugin discovery."""

import pytest

import lopal
from lopal import registry


def test_registered_method_is_fitted_with_params():
    calls = []

    def fit_fake(demos, scale=1):
        calls.append((tuple(demos), scale))
        return ("model", scale)

    lopal.register_method("Fake-Method", fit_fake, overwrite=True)
    assert "fake-method" in lopal.available_methods()
    assert lopal.fit([1, 2], "FAKE-method", scale=3) == ("model", 3)
    assert calls == [((1, 2), 3)]


def test_registering_a_different_function_twice_is_refused():
    lopal.register_method("twice", lambda demos: 1, overwrite=True)
    with pytest.raises(ValueError, match="already registered"):
        lopal.register_method("twice", lambda demos: 2)


def test_unknown_method_lists_available_names():
    lopal.register_method("known-one", lambda demos: 0, overwrite=True)
    with pytest.raises(lopal.UnknownMethodError, match="unknown method 'nope'.*known-one"):
        lopal.fit([], "nope")


def test_plugins_from_entry_points_are_imported_on_demand(monkeypatch):
    loaded = []

    class FakeEntryPoint:
        name = "plugin-x"

        def load(self):
            loaded.append(self.name)
            lopal.register_method("plugin-x", lambda demos: "from plugin", overwrite=True)

    class BrokenEntryPoint:
        name = "needs-missing-extra"

        def load(self):
            raise ImportError("torch is not installed")

    monkeypatch.setattr(registry, "_PLUGINS_LOADED", False)
    monkeypatch.setattr(registry, "_ENTRIES_LOADED", set())
    monkeypatch.setattr(
        registry.metadata, "entry_points",
        lambda group: [BrokenEntryPoint(), FakeEntryPoint()] if group == "lopal.methods" else [],
    )
    assert lopal.fit([], "plugin-x") == "from plugin"
    assert loaded == ["plugin-x"]


def test_layers_keep_their_dependency_direction():
    """`lopal` imports no gymnasium/simulator, importing the baselines loads no torch."""
    import subprocess
    import sys

    code = (
        "import sys, lopal, lopal.methods, lopal.ds, lopal.autonomy, lopal.shared_autonomy, "
        "lopal.teaching\n"
        "heavy = [m for m in ('gymnasium', 'pymunk', 'pybullet', 'lopal_envs', 'torch') "
        "if m in sys.modules]\n"
        "import lopal_baselines\n"
        "print(heavy, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[] False"


def test_asking_for_one_plugin_imports_only_that_plugin(monkeypatch):
    loaded = []

    def entry(name):
        class Entry:
            def load(self):
                loaded.append(name)
                lopal.register_method(name, lambda demos: name, overwrite=True)
        Entry.name = name
        return Entry()

    monkeypatch.setattr(registry, "_PLUGINS_LOADED", False)
    monkeypatch.setattr(registry, "_ENTRIES_LOADED", set())
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))
    monkeypatch.setattr(
        registry.metadata, "entry_points",
        lambda group: [entry("heavy-one"), entry("light-one")] if group == "lopal.methods" else [],
    )
    assert lopal.has_method("Light-One") and lopal.fit([], "light-one") == "light-one"
    assert loaded == ["light-one"]  # the heavy plugin (think: torch) was never imported
    assert not lopal.has_method("missing")  # unknown: every plugin is tried, then False
    assert loaded == ["light-one", "heavy-one"]


def test_default_evaluation_does_not_import_torch():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from lopal_envs.cli import evaluate\n"
        "try:\n"
        "    evaluate.main(['--methods', 'gmr', '--sessions', '0'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip().splitlines()[-1] == "False", out.stderr
