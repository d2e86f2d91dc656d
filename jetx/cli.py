"""The `jetx` command line: argument parsing only.

Every command parses its options and calls one `jetx.commands.<area>.<name>_command`, which calls the
library (jetx.trainer, jetx.explain, jetx.viz, ...: functions that return data, usable from Python too) and
does the printing, progress display and file writing. Bad input raises `jetx.errors.JetxError`, which
`main` prints as one line on stderr with exit code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from jetx.errors import JetxError
from jetx.limits import ID_MAX, MAX_COUNT, MAX_EPISODES, MAX_LEAVES, MAX_PREFS, MAX_ROLLOUTS, SEED_MAX

app = typer.Typer(
    name="jetx",
    help="Learn interpretable reward trees of fast-jet handling from pairwise preferences.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Learn interpretable reward trees of fast-jet handling from pairwise preferences."""


@app.command()
def version() -> None:
    """Print the versions of jetx and of the libraries its results depend on."""
    from jetx.commands.version import version_command

    version_command()


# --- flight core ----------------------------------------------------------------------------------


@app.command("fly")
def fly_cmd(
    task: str = typer.Option("chase", "--task", help="follow, chase or land."),
    policy: str = typer.Option("random", "--policy", help="random, or oracle (PETS on the oracle reward; "
                               "needs `jetx pretrain`)."),
    seed: int = typer.Option(0, "--seed", min=0, max=SEED_MAX, help="Seed of the initial conditions and the policy, 0 <= seed < 2**32."),
    csv_file: Optional[Path] = typer.Option(None, "--csv", help="Also write every step (state, action, "
                                            "features, oracle reward) to this CSV file."),
) -> None:
    """Fly one episode on JSBSim's F-16 and print a per-step table of key features and the oracle reward."""
    from jetx.commands.flight import fly_command

    fly_command(task, policy, seed, csv_file)


@app.command("demo")
def demo_cmd(
    seed: int = typer.Option(0, "--seed", min=0, max=SEED_MAX, help="Seed of every episode, 0 <= seed < 2**32."),
) -> None:
    """Fly one random-policy episode of each task; one line each: steps, return, end reason, min altitude."""
    from jetx.commands.flight import demo_command

    demo_command(seed)


# --- reward trees ---------------------------------------------------------------------------------


@app.command("fit")
def fit_cmd(
    trajectories: Path = typer.Option(..., "--trajectories", help="Trajectories CSV or Parquet: columns traj, t "
                                      "and one numeric column per feature."),
    preferences: Path = typer.Option(..., "--preferences", help="Preferences CSV or Parquet: columns a, b, p "
                                     "(P(a preferred to b); 0.5 = tie) and optionally annotator."),
    out: Path = typer.Option(..., "--out", help="Where to write the tree JSON."),
    recipe: str = typer.Option("jetx", "--recipe", help="jetx (jetx's own: Bradley-Terry growth, leaves linear in "
                               "at most 2 features, at most 15 terms, size by cross-validation) or paper (the "
                               "paper's, exactly); "
                               "or a model name of jetx train (tree, tree-var, tree-var-01, tree-jetx)."),
    split: Optional[str] = typer.Option(None, "--split", help="Paper recipe: growth criterion 0-1 (default) or "
                                        "var (CART baseline, pruned on cross-entropy)."),
    alpha: Optional[float] = typer.Option(None, "--alpha", help="Paper recipe: pruning penalty per leaf (default "
                                          "0.0025 on the 0-1 loss, 0.005 on var's cross-entropy)."),
    folds: Optional[int] = typer.Option(None, "--folds", help="Jetx recipe: cross-validation folds (default 5)."),
    max_leaves: Optional[int] = typer.Option(None, "--max-leaves", min=1, max=MAX_LEAVES,
                                             help="Leaf limit of growth (default 30 jetx, 100 paper)."),
    features: Optional[str] = typer.Option(None, "--features", help="Comma-separated feature columns "
                                           "(default: every numeric column besides traj and t)."),
    seed: int = typer.Option(0, "--seed", min=0, max=SEED_MAX, help="Seed of the fit (it is deterministic given it)."),
    sign: str = typer.Option("auto", "--sign", help="Common sign of the estimated returns: auto (paper recipe: "
                             "the sign with the lower held-out loss; jetx: learnt), positive or negative."),
    annotator: Optional[str] = typer.Option(None, "--annotator", help="Use only this annotator's preferences "
                                            "(one expert's tree; needs the annotator column)."),
) -> None:
    """Fit a reward tree to trajectories and pairwise preferences; print a summary and the tree's rules."""
    from jetx.commands.fit import fit_command

    fit_command(trajectories, preferences, out, recipe, split, alpha, folds, max_leaves, features, seed, sign,
                annotator)


@app.command("score")
def score_cmd(
    tree: Path = typer.Option(..., "--tree", help="A tree JSON written by `jetx fit` (or a run)."),
    trajectories: Path = typer.Option(..., "--trajectories", help="Trajectories CSV or Parquet with the tree's "
                                      "feature columns."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output CSV (or .parquet); default stdout."),
    per_step: bool = typer.Option(False, "--per-step", help="One row per step (traj, t, leaf, reward) instead "
                                  "of one per trajectory (traj, return)."),
) -> None:
    """Score trajectories with a reward tree: predicted return per trajectory, or reward per step."""
    from jetx.commands.fit import score_command

    score_command(tree, trajectories, out, per_step)


@app.command("query")
def query_cmd(
    trajectories: Path = typer.Option(..., "--trajectories", help="Trajectories CSV or Parquet (as jetx fit)."),
    preferences: Optional[Path] = typer.Option(
        None, "--preferences", help="Preferences answered so far (as jetx fit); may be empty or left out for "
        "the first round. Pairs in it are never asked again."),
    n: int = typer.Option(10, "--n", min=1, max=MAX_PREFS, help="How many pairs to ask next."),
    strategy: str = typer.Option("random", "--strategy", help="random (the paper's), disagreement, structure or "
                                 "mixed (docs/query.md)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Also write the pairs to this .csv (or .parquet / .pq) file."),
    seed: int = typer.Option(0, "--seed", min=0, max=SEED_MAX, help="Seed of the strategy's random draws (same seed, "
                             "same pairs), 0 <= seed < 2**32."),
    features: Optional[str] = typer.Option(None, "--features", help="Comma-separated feature columns "
                                           "(default: every numeric column besides traj and t)."),
    split: str = typer.Option("0-1", "--split", help="Split criterion of the trees a strategy fits: 0-1 or var."),
    sign: str = typer.Option("positive", "--sign", help="Sign of the return estimates of those trees."),
    annotator: Optional[str] = typer.Option(None, "--annotator", help="Learn from this annotator's answers only."),
    recipe: str = typer.Option("jetx", "--recipe", help="Recipe of the trees a strategy fits: jetx (default) or "
                               "paper (as jetx fit; jetx: better pairs, a slower fit)."),
) -> None:
    """Print the next pairs of logged flights to ask an expert about (a,b,why as CSV), skipping answered ones."""
    from jetx.commands.query import query_command

    query_command(trajectories, preferences, n, strategy, out, seed, features, split, sign, annotator, recipe)


# --- PETS agent -----------------------------------------------------------------------------------


@app.command("pretrain")
def pretrain_cmd(
    task: str = typer.Option(..., "--task", help="Task whose dynamics to learn: follow, chase or land."),
    transitions: int = typer.Option(100_000, "--transitions", min=2, max=MAX_COUNT, help="Uniform-random transitions to collect."),
    steps: int = typer.Option(100_000, "--steps", min=1, max=MAX_COUNT, help="Gradient steps per ensemble member (early stop allowed)."),
    batch: int = typer.Option(256, "--batch", min=1, max=1 << 20, help="Minibatch size."),
    out: Optional[Path] = typer.Option(None, "--out", help="Weights file (default jetx/assets/dynamics_<task>.pt)."),
    data: Optional[Path] = typer.Option(
        None, "--data", help="Transitions cache (.npz): read if it exists, else written after collecting."
    ),
    deterministic: bool = typer.Option(
        False, "--deterministic", help="Deterministic members (MSE) instead of Gaussian ones (NLL)."
    ),
    patience: int = typer.Option(
        10, "--patience", min=0, max=1_000_000, help="Stop after this many validation checks (every 1000 steps) without gain; 0: never."
    ),
    seed: int = typer.Option(0, "--seed", min=0, max=SEED_MAX, help="Seed of the data collection, initialisation and minibatches."),
    max_minutes: Optional[float] = typer.Option(
        None, "--max-minutes", help="Stop training after this long, keeping the best weights (Ctrl-C does too)."
    ),
    threads: int = typer.Option(1, "--threads", min=1, max=1024, help="Torch threads (1 is fastest on a busy 2-core machine)."),
    init: Optional[Path] = typer.Option(None, "--init", help="Continue training from this weights file."),
    activation: str = typer.Option(
        "relu", "--activation", help="Hidden nonlinearity: relu (authors' code, shipped files), leaky_relu or silu."
    ),
) -> None:
    """Pretrain the PETS dynamics ensemble of a task on uniform-random transitions."""
    from jetx.commands.pretrain import pretrain_command

    pretrain_command(task, transitions, steps, batch, out, data, deterministic, patience, seed, max_minutes, threads,
                     init, activation)


# --- online learning: train / eval / runs ---------------------------------------------------------


@app.command("train")
def train_cmd(
    task: Optional[str] = typer.Option(None, "--task", help="follow, chase or land (default chase)."),
    model: Optional[str] = typer.Option(None, "--model", help="tree-jetx (jetx's recipe, the default), tree (the "
                                        "paper's 0-1 tree), tree-var (variance baseline), tree-var-01, nn or oracle."),
    episodes: Optional[int] = typer.Option(None, "--episodes", min=1, max=MAX_EPISODES, help="Online episodes N_max (default 200)."),
    prefs: Optional[int] = typer.Option(None, "--prefs", min=0, max=MAX_PREFS, help="Preference budget K_max (default 1000)."),
    seed: Optional[int] = typer.Option(None, "--seed", min=0, max=SEED_MAX, help="Run seed (default 0)."),
    run: Optional[str] = typer.Option(None, "--run", help="Run folder (default runs/TASK-MODEL-SEED)."),
    resume_dir: Optional[str] = typer.Option(None, "--resume", help="Continue the killed run in this folder."),
    beta: Optional[float] = typer.Option(None, "--beta", help="Oracle Bradley-Terry temperature (default 0)."),
    gamma: Optional[float] = typer.Option(None, "--gamma", help="Oracle myopic discount (default 1)."),
    epsilon: Optional[float] = typer.Option(None, "--epsilon", help="Oracle mistake probability (default 0)."),
    alpha: Optional[float] = typer.Option(None, "--alpha", help="Paper recipes: tree size penalty per leaf "
                                          "(default 0.0025; tree-var 0.005 on its cross-entropy)."),
    max_leaves: Optional[int] = typer.Option(None, "--max-leaves", min=1, max=MAX_LEAVES,
                                             help="Tree size limit (default tree-jetx 30, paper recipes 100)."),
    dynamics: Optional[str] = typer.Option(
        None, "--dynamics", help="Dynamics weights from jetx pretrain --out (default: the task's shipped ones)."),
    config: Optional[str] = typer.Option(
        None, "--config", help="JSON file of further settings (planner_iterations, reference_rollouts, ...; "
        "see docs/training.md); flags win over it."),
    annotator: Optional[str] = typer.Option(
        None, "--annotator", help="Who labels: oracle (default), human (anyone in a `jetx label` session; the "
        "loop waits for answers) or one person's name (only their answers: their own tree)."),
    query: Optional[str] = typer.Option(
        None, "--query", help="How each new flight's partners are chosen: random (default, the paper's), "
        "disagreement, structure or mixed (see docs/query.md)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar or summary."),
) -> None:
    """Learn a reward model online from oracle preferences with a PETS agent (no options: a short demo)."""
    from jetx.commands.training import train_command

    overrides = dict(task=task, model=model, episodes=episodes, prefs=prefs, seed=seed, beta=beta, gamma=gamma,
                     epsilon=epsilon, alpha=alpha, max_leaves=max_leaves, dynamics=dynamics, annotator=annotator,
                     query=query)
    train_command(run, resume_dir, overrides, quiet, config_file=config)


@app.command("eval")
def eval_cmd(
    run: str = typer.Argument(..., help="A run folder made by jetx train."),
    rollouts: int = typer.Option(100, "--rollouts", min=1, max=MAX_ROLLOUTS, help="Episodes per agent (model, oracle, random)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    fresh: bool = typer.Option(False, "--fresh", help="Fly the oracle and random agents again instead of reusing "
                               "the run's reference rollouts (same numbers, slower)."),
) -> None:
    """Oracle regret ratio of a run's final reward model: (oracle - model) / (oracle - random) medians."""
    from jetx.commands.training import eval_command

    eval_command(run, rollouts, as_json, fresh)


@app.command("runs")
def runs_cmd(
    folder: str = typer.Argument("runs", help="A folder of runs, or one run."),
    as_json: bool = typer.Option(False, "--json", help="One JSON object per run."),
) -> None:
    """List runs with their state: task, model, episodes and preferences done, status, last metrics."""
    from jetx.commands.training import runs_command

    runs_command(folder, as_json)


# --- explanations ---------------------------------------------------------------------------------


@app.command("explain")
def explain_cmd(
    target: Path = typer.Argument(..., help="A run folder (jetx train) or a tree JSON (jetx fit)."),
    update: Optional[int] = typer.Option(None, "--update", help="Which update of a run (default the last)."),
    leaf: Optional[int] = typer.Option(None, "--leaf", help="Trace this leaf's reward to its trajectories."),
    compare: Optional[tuple[int, int]] = typer.Option(
        None, "--compare", help="Two leaves: the preferences that make one worth more than the other."
    ),
    traj: Optional[int] = typer.Option(None, "--traj", help="Tell this trajectory's story as a nested program."),
    t: Optional[int] = typer.Option(None, "--t", help="With --traj: explain this timestep."),
    counterfactual: bool = typer.Option(
        False, "--counterfactual", help="With --traj and --t: the smallest changes that would score more."
    ),
    max_changes: int = typer.Option(2, "--max-changes", min=1, max=5, help="Counterfactuals: features changed at most."),
    trajectories: Optional[Path] = typer.Option(
        None, "--trajectories", help="With a tree JSON: the trajectories file (CSV or Parquet) it was fitted on."
    ),
    preferences: Optional[Path] = typer.Option(
        None, "--preferences", help="With a tree JSON: the preferences file (CSV or Parquet) it was fitted on."
    ),
    task: Optional[str] = typer.Option(None, "--task", help="With a tree JSON: the task, for oracle comparisons."),
    as_json: bool = typer.Option(False, "--json", help="Print the explanation as JSON."),
    markdown: bool = typer.Option(False, "--markdown", help="Print the explanation as Markdown."),
) -> None:
    """Explain a reward tree: summary, leaf trace (--leaf), leaf comparison (--compare), trajectory story
    (--traj), one timestep (--traj --t) and its counterfactuals (--counterfactual)."""
    from jetx.commands.explain import explain_command

    if as_json and markdown:
        raise JetxError("choose one of --json and --markdown")
    fmt = "json" if as_json else "markdown" if markdown else "text"
    explain_command(target, update=update, leaf=leaf, compare=compare, traj=traj, t=t, counterfactual=counterfactual,
                    trajectories=trajectories, preferences=preferences, task=task, fmt=fmt, max_changes=max_changes)


@app.command("verify")
def verify_cmd(
    target: Path = typer.Argument(..., help="A run folder (jetx train) or a tree JSON (jetx fit)."),
    conditions: list[str] = typer.Argument(..., help="The region, e.g. \"alt < 50\" or \"alt < 50 and dist >= 10\" "
                                           "(several arguments are joined with and)."),
    update: Optional[int] = typer.Option(None, "--update", help="Which update of a run (default the last)."),
    trajectories: Optional[Path] = typer.Option(
        None, "--trajectories", help="With a tree JSON: its training trajectories, for exact timestep counts."),
    preferences: Optional[Path] = typer.Option(None, "--preferences", help="With a tree JSON: its preferences."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Exactly what a reward tree rewards over a region of feature space: the leaves meeting it, the reward
    range inside and outside, whether every reward inside is below (above) every reward outside, and the
    share of training timesteps there."""
    from jetx.commands.explain import verify_command

    verify_command(target, conditions, update=update, trajectories=trajectories, preferences=preferences,
                   fmt="json" if as_json else "text")


# --- tree diagrams and reports --------------------------------------------------------------------


@app.command("tree")
def tree_cmd(
    source: Path = typer.Argument(..., help="A run folder (jetx train) or a tree JSON (jetx fit)."),
    out: Optional[Path] = typer.Option(
        None, "--out", "-o", help="Output file: .svg, .pdf, .png or .dot (default: print the dot source)."
    ),
    update: Optional[int] = typer.Option(None, "--update", help="Which update of a run (default the last)."),
    features: Optional[str] = typer.Option(
        None, "--features", help="Draw only the subtree splitting on these features, e.g. dist,alt."
    ),
) -> None:
    """Draw a reward tree with Graphviz: rules, leaf rewards and counts, coloured by reward."""
    from jetx.commands.pictures import tree_command

    tree_command(source, out, update=update, features=features)


@app.command("report")
def report_cmd(
    runs: list[Path] = typer.Argument(..., help="One or more run folders (several: medians and IQR bands)."),
    out: Path = typer.Option(..., "--out", "-o", help="The .html file to write."),
    traj: Optional[list[int]] = typer.Option(None, "--traj", help="Trajectory id to explain (repeatable)."),
    features: Optional[str] = typer.Option(
        None, "--features", help="Two features for the partition plot and subtree, e.g. dist,alt."
    ),
    series: Optional[str] = typer.Option(
        None, "--series", help="Features of the trajectory time series (default: the oracle's)."
    ),
    update: Optional[int] = typer.Option(None, "--update", help="Update of the first run to show (default last)."),
    window: int = typer.Option(1, "--window", min=1, max=MAX_EPISODES, help="Sliding window of the learning-curve medians, in episodes."),
) -> None:
    """Write one self-contained HTML report (offline plotly) of one or several runs."""
    from jetx.commands.pictures import report_command

    report_command(runs, out, traj=traj or [], features=features, series=series, update=update, window=window)


# --- 3D viewers -----------------------------------------------------------------------------------


@app.command("view")
def view_cmd(
    run: Path = typer.Argument(..., help="A run folder (jetx train)."),
    update: Optional[int] = typer.Option(None, "--update", help="Reward-tree update whose leaves to show (default last)."),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on (other than loopback: anyone who can reach it sees the run)."),
    port: int = typer.Option(8080, "--port", min=0, max=65535, help="Port to listen on (0: any free port)."),
    traj: Optional[int] = typer.Option(None, "--traj", min=0, max=ID_MAX, help="Trajectory to choose first (default: best oracle return)."),
    leaf: Optional[int] = typer.Option(None, "--leaf", min=1, max=MAX_LEAVES, help="Start with only the trajectories visiting this leaf."),
) -> None:
    """Serve a 3D web viewer of the run's flights, coloured by leaf or return, until Ctrl-C."""
    from jetx.commands.view import view_command

    view_command(run, update, host, port, traj, leaf)


@app.command("replay")
def replay_cmd(
    run: Path = typer.Argument(..., help="A run folder (jetx train)."),
    traj: list[int] = typer.Option(..., "--traj", min=0, max=ID_MAX, help="Trajectory id to replay (repeatable)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output: .rrd (Rerun) or .acmi (Tacview)."),
    spawn: bool = typer.Option(False, "--spawn", help="Open the Rerun viewer (with --out X.rrd: also write it)."),
    update: Optional[int] = typer.Option(None, "--update", help="Reward-tree update whose leaves to show (default last)."),
    rate: Optional[float] = typer.Option(None, "--rate", help="Pose samples per second, 0.01 to 1000 (default 10)."),
    ref_lat: Optional[float] = typer.Option(None, "--ref-lat", help="Tacview: latitude of the local origin (default 54.0)."),
    ref_lon: Optional[float] = typer.Option(None, "--ref-lon", help="Tacview: longitude of the local origin (default 3.0)."),
    ref_alt: Optional[float] = typer.Option(None, "--ref-alt", help="Tacview: ground altitude there, -1000 to 10000 m (default 0)."),
) -> None:
    """Write trajectories as a Rerun recording (.rrd, or --spawn) or a Tacview flight file (.acmi)."""
    from jetx.commands.view import replay_command

    replay_command(run, traj, out, spawn, update, rate, ref_lat, ref_lon, ref_alt)


# --- sweeps ---------------------------------------------------------------------------------------


@app.command("sweep")
def sweep_cmd(
    spec: Path = typer.Argument(..., help="Sweep spec (TOML), e.g. sweeps/table1.toml."),
    out: Optional[Path] = typer.Option(
        None, "--out", "-o", help="Output folder (default runs/sweeps/NAME); re-use it to continue the sweep."),
    workers: Optional[int] = typer.Option(
        None, "--workers", "-j", min=1, max=1024, help="Runs at once (default: the usable cores; with --ray: the cluster's CPUs)."),
    ray: Optional[str] = typer.Option(
        None, "--ray", help="Run on Ray: 'local' (private instance here), 'auto' (this machine's cluster) or "
                            "the head's HOST:PORT / ray://HOST:PORT."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress view; only the closing summary."),
    dry_run: bool = typer.Option(False, "--dry-run", help="List the runs the spec expands to, run nothing."),
    results: Optional[Path] = typer.Option(
        None, "--results", help="Folder for each finished run's compact result file (default OUT/results), "
                                "e.g. docs/results/STUDY to commit as the study goes."),
) -> None:
    """Run every train + eval run of a sweep spec in parallel, resumably (re-run to continue)."""
    from jetx.commands.sweeps import sweep_command

    code = sweep_command(spec, out, workers, ray, quiet, dry_run, results)
    if code:
        raise typer.Exit(code)


@app.command("sweep-report")
def sweep_report_cmd(
    folder: Path = typer.Argument(..., help="A sweep output folder (or any folder of run folders)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="HTML report file (default FOLDER/report.html)."),
    window: Optional[int] = typer.Option(
        None, "--window", min=1, max=MAX_EPISODES, help="Learning-curve sliding window in episodes (default episodes / 20)."),
    img: Optional[Path] = typer.Option(
        None, "--img", help="Also write Figures 4 and 5 per task as PNG files into this folder (e.g. docs/img)."),
    commit: Optional[str] = typer.Option(
        None, "--commit", help="Of a results folder, report the files of this commit (default: the most common)."),
) -> None:
    """Table 1 (median, IQR, min and every repeat's ORR, beside the paper's) as Markdown and CSV, and an
    HTML report with the Figure 4 curves, Figure 5 trajectories and Figure 6 sensitivity panels, from
    run folders or from results files alone."""
    from jetx.commands.sweeps import sweep_report_command

    sweep_report_command(folder, out, window, img, commit)


# --- labelling sessions and experts ---------------------------------------------------------------


@app.command("label")
def label_cmd(
    run: Path = typer.Argument(..., help="The run folder to label (or one `jetx train --annotator human` is making)."),
    annotator: list[str] = typer.Option(..., "--annotator", help="Who labels (letters, digits, - and _); repeat "
                                        "for several experts, each with their own page and queue."),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on; off loopback every page needs "
                             "its per-session token (printed in its URL)."),
    port: int = typer.Option(8090, "--port", min=0, max=65535, help="Port to listen on (0: any free port)."),
    queue: str = typer.Option("online", "--queue", help="online (newest against random earlier ones, the "
                              "run's asked pairs first) or all (every pair, in random order)."),
    budget: Optional[int] = typer.Option(None, "--budget", min=1, max=MAX_PREFS, help="Answers each annotator should give in this "
                                         "run (default: until the queue is empty)."),
    require_token: bool = typer.Option(False, "--require-token", help="Demand the token on loopback too."),
    query: str = typer.Option("random", "--query", help="How the pairs after the run's asked ones are chosen: "
                              "random (the queue's own order), disagreement, structure or mixed (docs/query.md)."),
) -> None:
    """Label pairs of flights in the browser: 3D playback side by side or overlaid, answers saved at once."""
    from jetx.commands.label import label_command

    label_command(run, annotator, host, port, queue, budget, True if require_token else None, query)


@app.command("experts")
def experts_cmd(
    run: Path = typer.Argument(..., help="A run folder with several annotators' preferences."),
    annotator: Optional[list[str]] = typer.Option(None, "--annotator", help="Compare only these annotators "
                                                  "(repeatable; default: all of them, the oracle included)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    save_trees: Optional[Path] = typer.Option(None, "--save-trees", help="Also write each expert's tree JSON "
                                              "into this folder (EXPERT.json)."),
) -> None:
    """Compare experts: agreement, each tree against everyone's answers, self-contradictions, Bradley-Terry
    temperature against their own tree, and the rules where their trees differ most."""
    from jetx.commands.experts import experts_command

    experts_command(run, annotator, as_json=as_json, save_trees=save_trees)


# --- recorded sorties ------------------------------------------------------------------------------

from jetx.limits import MAX_SORTIE_STEPS  # noqa: E402 - kept with the commands that use it

@app.command("import")
def import_cmd(
    sources: list[Path] = typer.Argument(..., help="Recordings: ACMI text (.txt.acmi, .acmi), Tacview's zipped "
                                         ".zip.acmi, or CSV / Parquet state logs (docs/import.md)."),
    task: str = typer.Option(..., "--task", help="follow, chase or land."),
    ego: str = typer.Option(..., "--ego", help="The graded jet: object id, Name, Pilot or CallSign."),
    reference: str = typer.Option(..., "--reference", help="The reference jet (id, Name, Pilot or CallSign); "
                                  "for land runway:LAT,LON,ALT_M,HEADING_DEG."),
    out: Path = typer.Option(..., "--out", help="Features table to write (.csv or .parquet); the states go "
                             "beside it as NAME.states.csv / .parquet."),
    window: float = typer.Option(0.5, "--window", help="Half-width (s) of the local fits that estimate "
                                 "velocity and acceleration; wider smooths noisy recordings more."),
    max_steps: Optional[int] = typer.Option(None, "--max-steps", min=1, max=MAX_SORTIE_STEPS,
                                            help="Cut longer spans into episodes of this many 1 s steps."),
    run: Optional[Path] = typer.Option(None, "--run", help="Also write the sorties as a run folder, for view, "
                                       "replay, report and label."),
    tree: Optional[Path] = typer.Option(None, "--tree", help="With --run: a tree JSON whose leaves and rewards "
                                        "colour the views."),
) -> None:
    """Import recorded sorties (Tacview ACMI, state logs) as trajectories for jetx fit, score, explain, query."""
    from jetx.commands.sorties import import_command

    import_command(sources, task, ego, reference, out, window, max_steps, run, tree)


@app.command("grade")
def grade_cmd(
    sources: Optional[list[Path]] = typer.Argument(None, help="Recordings to grade (as jetx import), or use --live."),
    live: Optional[str] = typer.Option(None, "--live", help="HOST:PORT of a Tacview real-time telemetry host."),
    tree: Path = typer.Option(..., "--tree", help="A tree JSON written by `jetx fit` (or a run)."),
    task: str = typer.Option(..., "--task", help="follow, chase or land."),
    ego: str = typer.Option(..., "--ego", help="The graded jet: object id, Name, Pilot or CallSign."),
    reference: str = typer.Option(..., "--reference", help="The reference jet, or runway:LAT,LON,ALT_M,HEADING_DEG."),
    as_json: bool = typer.Option(False, "--json", help="One JSON object per line per episode."),
    password: str = typer.Option("", "--password", help="The telemetry host's password."),
    window: float = typer.Option(0.5, "--window", help="Half-width (s) of the velocity / acceleration fits."),
    max_steps: Optional[int] = typer.Option(None, "--max-steps", min=1, max=MAX_SORTIE_STEPS,
                                            help="Cut longer spans into episodes of this many steps."),
    retries: int = typer.Option(3, "--retries", min=0, max=1000, help="Live: reconnections tried in a row."),
    retry_delay: float = typer.Option(2.0, "--retry-delay", min=0.0, max=600.0, help="Live: seconds between them."),
    timeout: float = typer.Option(60.0, "--timeout", min=0.1, max=3600.0, help="Live: a silent stream is dropped "
                                  "after this many seconds."),
) -> None:
    """Grade recorded or live sorties with a reward tree: each episode's return and the leaves it visited."""
    from jetx.commands.sorties import grade_command

    grade_command(sources or [], live, tree, task, ego, reference, as_json, password, window, max_steps, retries,
                  retry_delay, timeout)


def _one_line(text: str) -> str:
    """A message as one terminal-safe line: whitespace runs become one space, control characters and lone
    surrogates (names read from files) visible escapes (`jetx.escape.terminal`)."""
    from jetx.escape import terminal

    return terminal(" ".join(str(text).split()))


def main(argv: Optional[list[str]] = None) -> None:
    """Console entry point: run the app; bad input of any kind ends in one line ``error: ...`` and exit 2.

    That covers `JetxError` from the library and click's usage errors (unknown option, bad or out-of-range
    value, missing argument: the option is named). Warnings that libraries raise while a command runs are
    held back: shown one line each after a command that succeeds, dropped when it fails, so they never
    come between the user and the error.
    """
    import warnings

    command = typer.main.get_command(app)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            code = command.main(args=argv, prog_name="jetx", standalone_mode=False)
        except JetxError as exc:
            typer.echo(f"error: {_one_line(exc)}", err=True)
            sys.exit(2)
        except KeyboardInterrupt:
            typer.echo("error: interrupted", err=True)
            sys.exit(130)
        except Exception as exc:  # click's own exceptions (typer may vendor click): told apart by class name
            kinds = {c.__name__ for c in type(exc).__mro__}
            if "NoArgsIsHelpError" in kinds:  # `jetx` alone: the help is already printed
                sys.exit(0)
            if "ClickException" in kinds:
                param = getattr(exc, "param", None)
                lo, hi = getattr(param, "min", None), getattr(param, "max", None)
                bounds = "" if lo is None and hi is None else \
                    f" (valid: {'' if lo is None else lo}..{'' if hi is None else hi})"
                typer.echo(f"error: {_one_line(exc.format_message())}{bounds}", err=True)
                sys.exit(2)
            if "Abort" in kinds:
                typer.echo("error: interrupted", err=True)
                sys.exit(130)
            raise
    for w in caught:
        typer.echo(f"warning: {_one_line(w.message)}", err=True)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
