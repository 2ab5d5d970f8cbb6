"""The ``swmctl`` command line: a thin typer layer over the library API.

Every command validates its input and turns a :class:`~swmctl.errors.SwmctlError` into one line
on stderr and exit code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer
from typer._click.exceptions import ClickException  # typer vendors click; its own classes are raised
from rich.console import Console
from rich.markup import escape

from swmctl.errors import SwmctlError

app = typer.Typer(
    name="swmctl",
    help="Semantic World Models: collect trajectories, build SAQA datasets, train the world model, "
    "ask it about the future, plan with it and evaluate.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)


# --- collect -----------------------------------------------------------------------------------


@app.command()
def collect(
    env: str = typer.Option("langtable", help="World: langtable | ogbench."),
    seeds: str = typer.Option("0-9", help="Episode seeds: ranges and lists, e.g. '0-300' or '0-9,20,30-35'."),
    policy: Optional[str] = typer.Option(None, help="play (scripted play over many subgoals; the default, "
                                         "world-model data) | expert (scripted oracle of --task) | random (uniform "
                                         "actions) | noisy (oracle with noise) | mix (OGBench: noisy expert on "
                                         "even seeds, play on odd, the paper's suboptimal data) | diffusion "
                                         "(--policy-run) | planner (a world model's planning agent, --policy-run, "
                                         "over --planner-base)."),
    task: Optional[str] = typer.Option(None, help="Task name: LangTable push_red_moon_to_blue_cube, reach_blue_cube, "
                                       "separate_green_star; OGBench reach_red, stack_blue_yellow. Required for "
                                       "expert and noisy."),
    out: Optional[Path] = typer.Option(None, help="Collection folder (created; re-running resumes it). "
                                       "Default: data/<env>_<policy>[_<task>][_ood]."),
    workers: int = typer.Option(1, min=1, help="Worker processes."),
    ood: bool = typer.Option(False, "--ood", help="Out-of-distribution variant (LangTable: novel block set; "
                             "OGBench: new background colour)."),
    noise_scale: Optional[float] = typer.Option(None, help="Noisy expert, or --policy diffusion: std of "
                                                "Gaussian action noise (in action units; default per world and "
                                                "policy: LangTable diffusion 0.003, OGBench diffusion 0.05)."),
    random_prob: Optional[float] = typer.Option(None, help="Noisy expert: probability of a uniform random action."),
    max_steps: Optional[int] = typer.Option(None, help="Episode length (default: the world's, e.g. 120 for LangTable)."),
    episodes_per_shard: int = typer.Option(50, min=1, help="Episodes per HDF5 shard."),
    branches: Optional[int] = typer.Option(None, help="Counterfactual branches: at every branch point, roll "
                                           "out this many alternative action chunks from the saved simulator "
                                           "state (physics only) and store their states with the episode."),
    branch_every: int = typer.Option(4, help="Trunk steps between branch points (with --branches)."),
    branch_horizon: int = typer.Option(16, help="Actions per branch chunk (with --branches)."),
    branch_kinds: Optional[str] = typer.Option(None, help="The kinds of the --branches chunks of every point, in "
                                               "order, kind*n repeating one, e.g. 'policy*4,oracle,push_away*2,"
                                               "oracle_noise' (LangTable: oracle, oracle_noise, oracle_rotated, "
                                               "other_push, other_reach, sweep, random, policy, push_away; "
                                               "OGBench: oracle, oracle_noise, oracle_rotated, oracle_flipped, "
                                               "other_grasp, other_stack, other_reach, random, policy). "
                                               "Default: the world's mix (half base-policy samples with "
                                               "--policy-run)."),
    policy_run: Optional[Path] = typer.Option(None, help="--policy diffusion: the base-policy run folder "
                                              "('swmctl train --kind policy'); its samples also become branches. "
                                              "--policy planner: the world-model run whose planning agent "
                                              "drives the trunk, so that the states where it plans become "
                                              "branch points."),
    planner_base: Optional[Path] = typer.Option(None, help="--policy planner: a base-policy run the agent plans "
                                                "from, as 'swmctl eval --policy' does (LangTable: gradient ascent "
                                                "from the best of 8 samples; OGBench: the best of 16); its samples "
                                                "also become branches. Without it: MPPI alone."),
    random_floor: bool = typer.Option(False, "--random-floor", help="OGBench: render each episode on a floor "
                                      "of its own random colour (a function of the seed), never near the --ood "
                                      "floor's hue, so a world model learns that the floor does not matter."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Collect trajectories (frames, actions, privileged states) into HDF5 shards.

    Resumable: finished episodes are kept, and re-running the same command skips them.
    Policies: expert | noisy | random | play | mix (OGBench) | diffusion (a trained base policy
    with --noise-scale action noise, replanning every 4 actions as the planners do) | planner
    (the planning agent of a trained world model, the same way: MPPI, or over --planner-base).
    """
    from swmctl.data.collect import collect as run_collect
    from swmctl.data.collect_checks import DEFAULT_POLICY, check_collect_request, default_collect_out
    from swmctl.envs import CollectConfig
    from swmctl.envs.base import parse_branch_kinds
    from swmctl.utils.lock import FolderLock
    from swmctl.utils.progress import collect_progress
    from swmctl.utils.seeds import parse_seed_spec

    seed_list = parse_seed_spec(seeds)
    policy = policy or DEFAULT_POLICY
    out_given = out is not None
    out = out if out_given else default_collect_out(env, policy, task, ood)
    if branches is not None and branches <= 0:
        raise SwmctlError(f"--branches must be >= 1, got {branches}")
    cfg = CollectConfig(env=env, policy=policy, task=task, ood=ood, noise_scale=noise_scale,
                        random_prob=random_prob, max_steps=max_steps, branches=branches or 0,
                        branch_every=branch_every, branch_horizon=branch_horizon,
                        branch_kinds=parse_branch_kinds(branch_kinds),
                        policy_run=None if policy_run is None else str(policy_run),
                        planner_base=None if planner_base is None else str(planner_base),
                        extra={"floor": "random"} if random_floor else {})
    check_collect_request(cfg, out)  # fail on bad input before the progress bar starts
    if not out_given:
        console.print(f"collecting {policy} episodes into {out} (the default --out)", highlight=False)
    with FolderLock(out), collect_progress(len(seed_list), progress) as on_episode:
        report = run_collect(cfg, seed_list, out, workers=workers, episodes_per_shard=episodes_per_shard,
                             on_episode=on_episode)
    out_console = Console()
    if report.interrupted:
        out_console.print(f"interrupted: {report.collected} new episodes kept in {out}; re-run the same command to resume")
        raise typer.Exit(130)
    out_console.print(
        f"collected {report.collected} episodes ({report.skipped} already there) into {out}: "
        f"{report.steps} steps in {report.wall_s:.1f} s = {report.steps_per_s:.1f} steps/s, "
        f"success {report.successes}/{report.collected}, rendering {100 * report.render_share:.0f}% of episode time")
    if report.branches:
        out_console.print(f"branches: {report.branches} chunks, {report.branch_states} branch states at "
                          f"{report.branch_states_per_s:.0f} states/s per worker")


@app.command("random-floors")
def random_floors(
    src: Path = typer.Argument(..., help="An OGBench collection made by 'swmctl collect --env ogbench'."),
    out: Path = typer.Option(..., help="The copy's folder (created; re-running resumes it)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Copy an OGBench collection with its frames rendered again on random floors.

    The same seeds, actions, states and branches; each episode's frames on the floor that
    'swmctl collect --random-floor' gives its seed (never near the --ood floor's hue). Nothing
    is simulated, so it costs only the rendering (about 20 ms a frame).
    """
    from swmctl.data.manifest import load_manifest
    from swmctl.envs.ogbench_cube.rerender import rerender_random_floors
    from swmctl.utils.lock import FolderLock
    from swmctl.utils.progress import count_progress

    if not (src / "manifest.json").is_file():
        raise SwmctlError(f"{src} is not a collection (no manifest.json; make one with 'swmctl collect')")
    total = len(load_manifest(src)["episodes"])
    with FolderLock(out), count_progress("render", total, progress) as on_episode:
        report = rerender_random_floors(src, out, on_episode=on_episode)
    if report.interrupted:
        Console().print(f"interrupted: {report.rendered} episodes kept in {out}; re-run the same command to resume")
        raise typer.Exit(130)
    Console().print(f"rendered {report.rendered} episodes ({report.skipped} already there, {report.frames} frames) "
                    f"on random floors into {out} in {report.wall_s:.1f} s")


# --- commands of the design that later issues build ----------------------------------------------


@app.command("make-saqa")
def make_saqa(
    data_dir: list[Path] = typer.Argument(None, help="Collection folder(s) made by 'swmctl collect'."),
    out: Optional[Path] = typer.Option(None, help="SAQA dataset folder."),
    horizons: int = typer.Option(4, help="Horizons sampled per state."),
    max_horizon: int = typer.Option(20, help="Largest horizon (actions) asked about."),
    seed: int = typer.Option(0, help="Random seed of horizon and question sampling."),
    stats: bool = typer.Option(False, "--stats", help="Print counts per family x answer x horizon bucket, "
                               "before and after balancing (alone with --out: of an existing dataset)."),
    per_family: int = typer.Option(2, help="Questions per family per (state, horizon)."),
    balance: bool = typer.Option(False, "--balance", help="Balance yes/no answers within each family while "
                                 "generating (training can also balance with sampling weights)."),
    test_seeds: Optional[str] = typer.Option(None, help="Held-out episode seeds, e.g. '250-300' (default: "
                                             "a fixed 10% of seeds by a hash of the seed)."),
    test_fraction: Optional[float] = typer.Option(None, help="Held-out fraction of seeds (fixed per-seed hash)."),
    stats_split: str = typer.Option("train", help="Split the --stats tables show: train | test | ood | all."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    branches: bool = typer.Option(True, "--branches/--no-branches", help="Also ask about the collections' "
                                  "counterfactual branches (grouped: one start and question, several chunks)."),
    branch_horizons: int = typer.Option(3, help="Horizons per branch point: the full chunk, its half, then "
                                        "random ones."),
) -> None:
    """Build a state-action-question-answer dataset from collected trajectories.

    Rows reference frames and actions by (collection, seed, start, horizon): saqa.parquet, meta.json, stats.json.
    """
    from swmctl.data.saqa.cli_impl import run_make_saqa

    run_make_saqa(data_dir or [], out, horizons=horizons, max_horizon=max_horizon, seed=seed, stats=stats,
                  per_family=per_family, balance=balance, test_seeds=test_seeds, test_fraction=test_fraction,
                  stats_split=stats_split, progress=progress, branches=branches, branch_horizons=branch_horizons)


@app.command()
def train(
    saqa: Optional[Path] = typer.Option(None, help="SAQA dataset folder made by 'swmctl make-saqa' (world model)."),
    data: Optional[list[Path]] = typer.Option(None, help="Collection folder(s) made by 'swmctl collect' "
                                              "(--kind policy; repeatable)."),
    task: Optional[str] = typer.Option(None, help="Task whose successful episodes train the policy "
                                       "(--kind policy), e.g. push_red_moon_to_blue_cube."),
    out: Optional[Path] = typer.Option(None, help="Run folder: best/ and last/ checkpoints, trainer_state.pt, "
                                       "log.jsonl. Re-running the same command resumes it."),
    kind: str = typer.Option("swm", help="swm (world model) | policy (diffusion base policy) | idql (IDQL "
                             "baseline, --data --task) | avd (video-diffusion baseline, --data)."),
    config: Optional[Path] = typer.Option(None, help="YAML config overriding the defaults (lr, batch sizes, "
                                          "aux_weight, eval_every, model: {...})."),
    max_minutes: Optional[float] = typer.Option(None, help="Wall-clock budget in minutes (default 60)."),
    max_steps: Optional[int] = typer.Option(None, help="Step budget (default 100000)."),
    seed: Optional[int] = typer.Option(None, help="Random seed (default 0)."),
    base_model: Optional[Path] = typer.Option(None, help="Local Hugging Face checkpoint (e.g. PaliGemma) to fine-tune."),
    lora: bool = typer.Option(False, "--lora", help="Fine-tune with LoRA adapters (peft)."),
    init_from: Optional[Path] = typer.Option(None, help="Fine-tune a trained world model (a run folder or checkpoint, "
                                             "e.g. swmctl/pretrained/swm_langtable) on --saqa: its weights and "
                                             "tokenizer, a fresh optimiser and learning-rate schedule. With --kind "
                                             "policy: a trained base policy (e.g. swmctl/pretrained/"
                                             "policy_stack_blue_yellow), its network, weights and action "
                                             "normalisation, to train longer or on new data."),
    eval_only: bool = typer.Option(False, "--eval-only", help="Only evaluate --model on --saqa: accuracy per "
                                   "family and horizon bucket, in and out of distribution, calibration (ECE)."),
    model: Optional[Path] = typer.Option(None, help="Trained run folder (with --eval-only)."),
    json_out: bool = typer.Option(False, "--json", help="With --eval-only: print JSON."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar (policy, IDQL)."),
) -> None:
    """Train the Semantic World Model (default) or a base diffusion policy (--kind policy --data DIR --task TASK).

    Multi-GPU: accelerate launch -m swmctl train ...; CPU processes: torchrun --nproc_per_node 2 -m swmctl train ...
    """
    from swmctl.training import TrainRequest, run_training

    run_training(TrainRequest(kind=kind, saqa=saqa, data=data, task=task, out=out, config=config,
                              max_minutes=max_minutes, max_steps=max_steps, seed=seed, base_model=base_model,
                              lora=lora, init_from=init_from, eval_only=eval_only, model=model,
                              json_out=json_out, progress=progress))


@app.command()
def ask(
    image: Optional[Path] = typer.Argument(None, help="Current camera image (PNG), e.g. a saved frame."),
    questions: Optional[list[str]] = typer.Argument(None, help="One or more yes/no questions about the future."),
    actions: Optional[Path] = typer.Option(None, help="Action sequence (.npy, shape (T, action_dim)); omit to ask "
                                           "about the current image."),
    model: Optional[Path] = typer.Option(None, help="Trained run folder (its best/ checkpoint) or a checkpoint "
                                         "(default: the shipped world model of the image's world)."),
    world: Optional[str] = typer.Option(None, help="langtable | ogbench: which shipped world model to use without "
                                        "--model (default: told by the image size, 180x320 or 224x224)."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON for scripts."),
    attention: Optional[Path] = typer.Option(None, help="Also save the named objects' and the robot's attention "
                                             "maps over the image, now and after the actions (PNG)."),
) -> None:
    """Ask the world model yes/no questions about the state after the actions."""
    from swmctl.model.commands import run_ask

    run_ask(image, questions, actions, model, json_out, attention=attention, world=world)


@app.command()
def plan(
    model: Optional[Path] = typer.Option(None, help="Trained world-model run folder (its best/ checkpoint; "
                                         "default: the shipped world model of the task's world)."),
    task: Optional[str] = typer.Option(None, help="Task name, e.g. reach_blue_cube, push_red_moon_to_blue_cube, "
                                       "separate_green_star_from_red_moon_and_blue_cube (spec: templates/tasks/)."),
    image: Optional[Path] = typer.Option(None, help="Current camera image (PNG) at the camera's resolution."),
    planner: str = typer.Option("mppi", help="mppi | gradient."),
    proposal: Optional[Path] = typer.Option(None, help="Initial action sequence (.npy, (horizon, action_dim)): "
                                            "the start of gradient planning, MPPI's first candidate."),
    settings: Optional[list[str]] = typer.Option(None, "--set", help="Planner setting key=value, repeatable "
                                                 "(mppi: iterations, samples, elites, temperature, init_std, "
                                                 "std_min, std_max; gradient: iterations, lr, clip)."),
    out: Path = typer.Option(Path("plan.npy"), help="Where the planned actions are written (.npy)."),
    subgoal: int = typer.Option(1, help="Which subgoal of a multi-step task to plan for (1-based)."),
    horizon: int = typer.Option(16, help="Actions planned."),
    subchunk: int = typer.Option(8, help="The value sums p(desired) over prefixes of this many actions."),
    seed: int = typer.Option(0, help="Seed of the planner's random generator."),
    objective: Optional[str] = typer.Option(None, help="Planning value for every subgoal: logprob (sum of weight x log "
                                            "p(desired): it still ranks candidates when none makes an answer likely "
                                            "yet) | prob (the paper's sum of weight x p). Default: each subgoal's "
                                            "spec, logprob unless it says 'objective: prob' (OGBench placing)."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON for scripts."),
) -> None:
    """Plan an action chunk that makes the task's desired answers likely.

    Prints the planned actions, the value before/after and the time, and writes them to --out.
    """
    from swmctl.planning.commands import PlanRequest, run_plan

    run_plan(PlanRequest(task=task, image=image, model=model, planner=planner, proposal=proposal, settings=settings,
                         out=out, subgoal=subgoal, horizon=horizon, subchunk=subchunk, seed=seed,
                         objective=objective, json_out=json_out))


@app.command("eval")
def eval_cmd(
    task: Optional[str] = typer.Option(None, help="Task name (see swmctl plan --help)."),
    model: Optional[Path] = typer.Option(None, help="World-model run folder (default: the shipped world model "
                                         "of the task's world)."),
    policy: Optional[list[Path]] = typer.Option(None, help="Base-policy run folder: its proposals start the "
                                                "planner (or act alone with --planner none). Repeat it once per "
                                                "subgoal of a multi-step task to switch policies with the subgoal. "
                                                "Default when neither --model nor --policy is given: the task's "
                                                "shipped base policy, if one is shipped."),
    planner: str = typer.Option("auto", help="auto | mppi | gradient | select (the best of --proposals base-policy "
                                "samples, unrefined) | avd (MPPI on AVD-predicted frames, --avd) | "
                                "idql (--policy IDQL_RUN acts alone) | none (the base policy alone). auto, when a "
                                "base policy proposes (one, or one per subgoal): LangTable, gradient ascent from the "
                                "best of 8 samples; OGBench, the best of 16 unrefined (select); the planners "
                                "measured best, docs/base-policy.md; the paper's setting: --planner gradient "
                                "--proposals 1. Without a base policy: MPPI."),
    avd: Optional[Path] = typer.Option(None, help="--planner avd: the video-diffusion run ('swmctl train --kind avd'); default: the one shipped for the world, where one is."),
    seeds: str = typer.Option("6000-6049", help="Evaluation seeds, e.g. 6000-6049."),
    ood: bool = typer.Option(False, "--ood", help="Out-of-distribution variant (LangTable: the OOD block set; "
                             "OGBench: the new floor colour)."),
    out: Optional[Path] = typer.Option(None, help="Output folder: eval_info.json, episodes/, videos/ "
                                       "(default eval/TASK_PLANNER). Re-running resumes it."),
    workers: int = typer.Option(1, min=1, help="Parallel episode workers (processes)."),
    videos: int = typer.Option(2, min=0, help="Record mp4 videos of the first N seeds."),
    settings: Optional[list[str]] = typer.Option(None, "--set", help="Planner setting key=value, repeatable."),
    execute: int = typer.Option(4, help="Actions executed from each plan before replanning."),
    horizon: int = typer.Option(16, help="Actions planned."),
    subchunk: int = typer.Option(8, help="Value prefix length."),
    proposals: Optional[int] = typer.Option(None, help="Base-policy samples per plan (MPPI candidates / gradient "
                                            "starts / select's choices). Default with base policies: 8 for "
                                            "gradient and select, 16 for OGBench's default select; else 1."),
    objective: Optional[str] = typer.Option(None, help="Planning value for every subgoal: logprob (sum of weight x log "
                                            "p(desired): it still ranks candidates when none makes an answer likely "
                                            "yet) | prob (the paper's sum of weight x p). Default: prob for "
                                            "gradient over base policies (measured better on the push table), "
                                            "else each subgoal's spec, logprob unless it says 'objective: prob'."),
    max_steps: Optional[int] = typer.Option(None, help="Episode length (default: LangTable 120, OGBench 200)."),
    done_threshold: Optional[float] = typer.Option(None, help="Completion test for every subgoal: the zero-horizon "
                                                   "p(desired) that judges it done, in (0, 1). Default: each "
                                                   "subgoal's spec (the paper's 0.9)."),
    undo_threshold: Optional[float] = typer.Option(None, help="Go back to a subgoal already passed when its "
                                                   "zero-horizon p(desired) falls below this (a dropped cube), "
                                                   "in (0, the completion threshold). Default: each subgoal's "
                                                   "spec; the shipped specs never go back."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    json_out: bool = typer.Option(False, "--json", help="Print the aggregate as JSON."),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html into the output folder."),
) -> None:
    """Closed-loop evaluation: replan every --execute actions; success rate with a 95% Wilson interval.

    Writes eval_info.json (per-episode seeds and outcomes, aggregates), episodes/, videos/ and report.html.
    """
    from swmctl.planning.commands import EvalRequest, run_eval

    run_eval(EvalRequest(task=task, model=model, policy=policy, planner=planner, seeds=seeds, ood=ood, out=out,
                         workers=workers, videos=videos, settings=settings, execute=execute, horizon=horizon,
                         subchunk=subchunk, proposals=proposals, max_steps=max_steps, objective=objective,
                         done_threshold=done_threshold, undo_threshold=undo_threshold, avd=avd,
                         progress=progress, json_out=json_out, report=report))


@app.command("compare")
def compare_cmd(
    a: Path = typer.Argument(..., help="An evaluation folder ('swmctl eval --out A')."),
    b: Path = typer.Argument(..., help="Another, of the same seeds."),
    json_out: bool = typer.Option(False, "--json", help="Print the comparison as JSON."),
) -> None:
    """Compare two evaluations of the same seeds, paired by seed.

    Prints each one's success with a 95% Wilson interval, the seeds won by one alone, and the
    exact McNemar p-value of that split (over the seeds both finished).
    """
    import json

    from swmctl.evaluation.paired import compare_evals

    r = compare_evals(a, b).to_dict()
    if json_out:
        print(json.dumps(r))
        return
    n, out = r["episodes"], Console()
    for name, path in (("a", a), ("b", b)):
        lo, hi = r[f"ci95_{name}"]
        out.print(f"{name.upper()}: {r[f'successes_{name}']}/{n} = {100 * r[f'successes_{name}'] / n:.1f}% "
                  f"[{lo:.1f}, {hi:.1f}]  {path}", highlight=False)
    out.print(f"won by A alone: {len(r['only_a'])} {r['only_a']}\nwon by B alone: {len(r['only_b'])} "
              f"{r['only_b']}\nexact McNemar p = {r['p_value']:.3g}", highlight=False)
    if r["unpaired_a"] or r["unpaired_b"]:
        out.print(f"left out: {r['unpaired_a']} seeds only A finished, {r['unpaired_b']} only B", highlight=False)


@app.command("report")
def report_cmd(
    paths: Optional[list[Path]] = typer.Argument(None, help="Eval folders ('swmctl eval'), training runs "
                                                 "('swmctl train', world model or --kind policy) and "
                                                 "'swmctl train --eval-only --json' output files."),
    out: Path = typer.Option(Path("report.html"), help="The HTML page (videos are linked relative to it)."),
) -> None:
    """One static HTML page: success with 95% intervals, episodes, videos, plots, accuracy, training curves."""
    from swmctl.report import write_report

    Console().print(f"wrote {write_report(paths or [], out)}", highlight=False)


@app.command("bench-speed")
def bench_speed(
    model: Optional[Path] = typer.Option(None, help="World-model run folder (default: an untrained default-size "
                                         "embedded model, which costs the same)."),
    world: str = typer.Option("langtable", help="langtable | ogbench (without --model)."),
    task: Optional[str] = typer.Option(None, help="Task whose questions are scored (default: reach)."),
    repeats: int = typer.Option(5, min=1, help="Timed plans per planner (the median is reported)."),
    avd: Optional[Path] = typer.Option(None, help="AVD run folder (default: an untrained default-size AVD model)."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Time one planned action chunk for each planner, and batched against per-row scoring.

    Planners: MPPI (8 iterations x 16 samples), gradient (10 iterations, one candidate) and AVD
    (MPPI 10 x 16 on predicted frames); horizon 16, sub-chunk 8.
    """
    from swmctl.planning.commands import run_bench_speed

    run_bench_speed(model, world, task, repeats, json_out, avd=avd)


def main() -> None:
    """Console entry point."""
    try:
        code = app(standalone_mode=False)
    except SwmctlError as e:
        console.print(f"[red]error:[/red] {escape(str(e))}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        console.print("aborted")
        sys.exit(130)
    except KeyboardInterrupt:
        console.print("interrupted")
        sys.exit(130)
    except ClickException as e:  # usage errors arrive here in non-standalone mode: one line too
        ctx = getattr(e, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        console.print(f"[red]error:[/red] {escape(' '.join(e.format_message().split()) + hint)}", highlight=False,
                      soft_wrap=True)
        sys.exit(e.exit_code)
    # In non-standalone mode typer returns the code of `typer.Exit(code)` and turns Ctrl-C (and
    # SIGTERM while a worker pool runs) into a returned 130 instead of raising: without this an
    # interrupted command would exit 0. The commands say what they kept themselves.
    if isinstance(code, int) and code != 0:
        sys.exit(code)


if __name__ == "__main__":
    main()
