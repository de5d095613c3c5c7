"""Sweep files: the bundled ones plan, names and precedence are as documented, and every
malformed file is an error that names the bad key."""

from __future__ import annotations

import textwrap

import pytest

from tirelay.cli import main
from tirelay.train.experiments.sweep import SweepError, bundled_names, plan_sweep, resolve_sweep_file

BASE = """
[env]
n_uavs = 2
n_ground = 3
max_steps = 20
[train]
worlds = 16
[budget.quick]
steps = 320
seeds = 2
[[run]]
algo = "mixgreedy"
eps = 0.9
label = "MG"
[[run]]
algo = "mappo"
label = "MAPPO"
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.mark.parametrize("name, budget", [(f, b) for f in ("fig3", "fig5", "fig6", "fig7", "fig10", "fig11a", "fig11b")
                                          for b in ("quick", "paper")] + [("a2g", "quick"), ("a2g", "full"),
                                                                           ("lanes", "quick"), ("lanes", "full"),
                                                                           ("fast", "quick"), ("fast", "full")])
def test_every_bundled_sweep_plans_at_both_budgets(name, budget):
    plan = plan_sweep(resolve_sweep_file(name), budget)
    assert plan.runs and all(r.train["steps"] > 0 for r in plan.runs)
    assert any(r.train.get("algo") == "mappo" for r in plan.runs), "every figure compares against MAPPO"


def test_bare_names_and_aliases_resolve_to_the_bundled_files():
    assert resolve_sweep_file("fig3").name == "fig3.toml"
    assert resolve_sweep_file("fig4").name == "fig3.toml"  # Fig. 4 is a report of Fig. 3's runs
    assert resolve_sweep_file("fig8").name == "fig6.toml"
    assert {"fig3", "fig5", "fig6", "fig7", "fig10", "fig11a", "fig11b"} <= set(bundled_names())
    with pytest.raises(FileNotFoundError, match="bundled: .*fig3"):
        resolve_sweep_file("fig99")


def test_runs_are_named_from_their_parameters_and_crossed_with_the_grid(tmp_path):
    plan = plan_sweep(write(tmp_path, BASE + "[grid]\nn_nfz = [1, [2, 4]]\n"))
    assert [r.name for r in plan.runs] == ["algo=mixgreedy,eps=0.9,n_nfz=1", "algo=mappo,n_nfz=1",
                                           "algo=mixgreedy,eps=0.9,n_nfz=2-4", "algo=mappo,n_nfz=2-4"]
    r = plan.runs[2]
    assert r.method == {"algo": "mixgreedy", "eps": 0.9} and r.setting == {"n_nfz": [2, 4]}
    assert r.env["n_nfz"] == [2, 4] and r.env["n_uavs"] == 2
    assert (r.train["steps"], r.train["seeds"], r.train["worlds"]) == (320, 2, 16)


def test_run_values_override_the_budget_and_the_budget_overrides_train(tmp_path):
    text = BASE.replace('label = "MAPPO"', 'label = "MAPPO"\nsteps = 640').replace("[train]\n", "[train]\nseeds = 5\n")
    plan = plan_sweep(write(tmp_path, text))
    assert [r.train["steps"] for r in plan.runs] == [320, 640]
    assert [r.train["seeds"] for r in plan.runs] == [2, 2]


@pytest.mark.parametrize("edit, fragment", [
    (lambda t: t + "[trian]\nlr = 1\n", "unknown table [trian]"),
    (lambda t: t.replace("[train]\n", "[train]\nepsilon = 0.5\n"), "unknown key 'epsilon'"),
    (lambda t: t.replace("[train]\n", "[train]\nn_nfz = 4\n"), "it belongs in [env]"),
    (lambda t: t.replace("[env]\n", "[env]\nn_drones = 4\n"), "unknown key 'n_drones'"),
    (lambda t: t.replace("[env]\n", "[env]\nn_grond = 4\n"), "unknown key 'n_grond': not a RelayConfig field "
                                                              "(did you mean n_ground?); `tirelay config fields`"),
    (lambda t: t + "[grid]\nhiden = [8, 16]\n", "unknown key 'hiden' (did you mean hidden?)"),
    (lambda t: t + "[grid]\nn_drones = [1, 2]\n", "unknown key 'n_drones'"),
    (lambda t: t + "[grid]\nn_nfz = 3\n", "n_nfz must be a non-empty list"),
    (lambda t: t + "[grid]\nseeds = [1, 2]\n", "'seeds' cannot be swept"),
    (lambda t: t.replace("steps = 320", 'steps = "many"'), "steps must be an integer"),
    (lambda t: t.replace("worlds = 16", "worlds = 1.5"), "worlds must be an integer"),
    (lambda t: t.replace("eps = 0.9", 'eps = "high"'), "eps must be a number"),
    (lambda t: t.replace("n_uavs = 2", 'n_uavs = "two"'), "n_uavs must be an integer"),
    (lambda t: t.replace("seeds = 2\n", ""), "missing 'seeds'"),
    (lambda t: t.replace('algo = "mappo"', 'algo = "dqn"'), "algo must be one of"),
    (lambda t: t.replace('label = "MG"', 'label = "MG"\ncolour = "red"'), "unknown key 'colour'"),
    (lambda t: t + "[evaluate]\nepisodes = 0\n", "episodes must be >= 1"),
    (lambda t: t + "[evaluate]\nrepeats = 3\n", "unknown key 'repeats'"),
    (lambda t: t + "[evaluate]\nbuiltin = [\"heuristc\"]\n", "did you mean heuristic"),
    (lambda t: t + "[evaluate.at]\nn_uavs = [3]\n", "changes the policy's input"),
    (lambda t: t + "[evaluate.at]\nn_nfz = [40]\n", "n_nfz must be <= 32"),
    (lambda t: t + "[paper]\naverage_reward = { MGX = 1.0 }\n", "unknown key 'MGX'"),
    (lambda t: t + "[paper]\nlead_over_mappo_pct = \"lots\"\n", "lead_over_mappo_pct must be a number"),
    (lambda t: t + "[sweep]\nnmae = \"x\"\n", "unknown key 'nmae' (did you mean name?)"),
    (lambda t: t + "[[run]]\nalgo = \"mappo\"\nlabel = \"MAPPO\"\n", "more than once"),
])
def test_a_malformed_sweep_file_is_an_error_naming_the_bad_key(tmp_path, edit, fragment):
    with pytest.raises(SweepError, match=_literal(fragment)):
        plan_sweep(write(tmp_path, edit(BASE)))


def test_the_command_reports_a_malformed_file_with_the_key_and_writes_nothing(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("[train]\n", "[train]\nlearning_rate = 0.1\n"))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "learning_rate" in err and "[train]" in err and str(path) in err
    assert not out.exists()


def test_budget_choice_is_explicit_when_ambiguous(tmp_path):
    text = BASE + "[budget.paper]\nsteps = 640\nseeds = 3\n"
    assert plan_sweep(write(tmp_path, text)).budget == "quick"  # quick is the default
    assert plan_sweep(write(tmp_path, text), "paper").runs[0].train["seeds"] == 3
    with pytest.raises(SweepError, match="no budget 'huge'"):
        plan_sweep(write(tmp_path, text), "huge")


def _literal(s: str) -> str:
    import re

    return re.escape(s)
