"""The command line: every subcommand has --help; bad input gives one line and exit code 2."""

import subprocess
import sys

import pytest

COMMANDS = ["collect", "make-saqa", "train", "ask", "plan", "eval", "bench-speed"]


def swmctl(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "swmctl", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("cmd", COMMANDS)
def test_every_command_has_help(cmd):
    r = swmctl(cmd, "--help")
    assert r.returncode == 0 and "Usage" in r.stdout and len(r.stdout) > 200


@pytest.mark.parametrize("args, msg", [
    (["collect", "--seeds", "5-2", "--out", "X"], "bad seed range"),
    (["collect", "--seeds", "0-1", "--env", "mars", "--out", "X"], "unknown env"),
    (["collect", "--seeds", "0", "--policy", "expert", "--out", "X"], "needs --task"),
    (["collect", "--seeds", "0", "--task", "push_red_moon_to_moon", "--out", "X"], "unknown task"),
])
def test_bad_collect_input_is_one_line_exit_2(tmp_path, args, msg):
    args = [a if a != "X" else str(tmp_path / "out") for a in args]
    r = swmctl(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and msg in lines[0] and "Traceback" not in r.stderr


def test_collect_prints_a_summary(tmp_path):
    r = swmctl("collect", "--seeds", "0-1", "--policy", "expert", "--task", "reach_blue_cube",
               "--out", str(tmp_path / "c"))
    assert r.returncode == 0, r.stderr
    assert "collected 2 episodes" in r.stdout and "steps/s" in r.stdout and "success 2/2" in r.stdout
    assert "collect" in r.stderr  # the progress bar (stderr)
    r = swmctl("collect", "--seeds", "0-2", "--policy", "expert", "--task", "reach_blue_cube",
               "--out", str(tmp_path / "c"), "--no-progress")  # resumes: one new episode, no bar
    assert r.returncode == 0, r.stderr
    assert "collected 1 episodes (2 already there)" in r.stdout and r.stderr.strip() == ""


def test_unknown_option_is_a_usage_error_not_a_traceback():
    r = swmctl("collect", "--no-such-flag")
    assert r.returncode == 2
    out = r.stdout + r.stderr
    assert "No such option" in out and "Traceback" not in out


def test_train_request_routes_to_the_trainer_of_its_kind(monkeypatch, tmp_path):
    from swmctl.errors import SwmctlError
    from swmctl.policies import commands as policy_commands
    from swmctl.training import TrainRequest, run_training

    seen = {}
    monkeypatch.setattr(policy_commands, "run_train_idql", lambda *a, **k: seen.update(idql=(a, k)) or "idql")
    req = TrainRequest(kind="idql", data=[tmp_path], task="push_red_moon_to_blue_cube", out=tmp_path / "o",
                       max_steps=5, seed=1, progress=False)
    assert run_training(req) == "idql"
    args, kwargs = seen["idql"]
    assert args[:3] == ([tmp_path], "push_red_moon_to_blue_cube", tmp_path / "o")
    assert kwargs == {"max_minutes": None, "max_steps": 5, "seed": 1, "progress": False}
    with pytest.raises(SwmctlError, match="--kind must be swm, policy, idql or avd"):
        run_training(TrainRequest(kind="vae"))
    # --init-from goes to the policy trainer, and is refused (not ignored) by the baselines
    monkeypatch.setattr(policy_commands, "run_train_policy", lambda *a, **k: seen.update(policy=(a, k)) or "policy")
    assert run_training(TrainRequest(kind="policy", data=[tmp_path], task="stack_blue_yellow", out=tmp_path / "o",
                                     init_from=tmp_path / "base")) == "policy"
    assert seen["policy"][1]["init_from"] == tmp_path / "base"
    for kind in ("idql", "avd"):
        with pytest.raises(SwmctlError, match="--init-from applies to --kind swm"):
            run_training(TrainRequest(kind=kind, data=[tmp_path], task="stack_blue_yellow", out=tmp_path / "o",
                                      init_from=tmp_path / "base"))


def test_an_interrupted_command_exits_130_not_0(monkeypatch):
    """typer (non-standalone) returns 130 on Ctrl-C instead of raising: main() must exit with it."""
    import swmctl.cli as cli
    import swmctl.planning.commands as commands

    def interrupted(req):
        raise KeyboardInterrupt

    monkeypatch.setattr(commands, "run_eval", interrupted)
    monkeypatch.setattr(sys, "argv", ["swmctl", "eval", "--task", "push_red_moon_to_blue_cube", "--planner", "none"])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    assert exit_info.value.code == 130
