"""Long reproduction runs (marked slow: `make test-slow`)."""
from pathlib import Path

import pytest

from framework.cli import main
from framework.interfaces import EnumerationTask
from framework.physics.packing import bidisperse_diameters, observe
from framework.store import Store
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.fire import Fire

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"


@pytest.mark.slow
def test_n6_frictionless_yaml_finds_the_20_packings(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path}/n6.db"
    assert main(["--db", db, "run", str(EXPERIMENTS / "n6_frictionless.yaml"), "--no-progress"]) == 0
    store = Store(db)
    obs = {o.observable: o.value for o in store.observables(store.find_experiment("n6_frictionless").id)}
    assert obs["N_s"] == 20 and obs["distinct"] == 20
    assert obs["isostatic_fraction"] == 1.0 and obs["in_window_fraction"] == 1.0


@pytest.mark.slow
def test_a_1024_disk_packing_is_isostatic_in_the_window():
    n = 1024
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=Frictionless(), minimizer=Fire(),
                           seed=1024)
    p = next(Jamming().generate(task))
    assert p.meta["status"] == "jammed"
    assert 1e-16 < p.energy / n < 2e-16
    net, o = observe(p, 3)
    # never hypostatic; at V/N ~ 1.5e-16 the packing sits ~1e-8 past onset and
    # in a large system a near contact or two may close (seen: N_c = 2N'), so
    # allow a handful of extra contacts, not more
    assert 2 * o.n_prime - 1 <= o.n_contacts <= 2 * o.n_prime - 1 + 5
    assert 0.9 < o.n_prime / n < 1.0   # a few percent rattlers
    assert 0.80 < o.phi < 0.86
