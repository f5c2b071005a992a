"""Does the search-pair share chosen for fine-tuning suit training from scratch? (docs/results.md, "End-to-end
rows trained until validation success stops rising")

    python experiments/search_share_from_scratch.py [row=30k_lstm_5_search_long] [shares=0.15] [lr=CHOSEN] [threads=1] [out=DIR]

A ``*_search_long`` row trains from scratch with the search share its ``*_search`` row chose on validation
while fine-tuning the paper-recipe policy (``ptzlab.paper.fig4.long.long_search_settings``). This script
trains ``row`` the same way (the shipped learning-rate choice, the success stop rule, the same seed and
data) with each share in ``shares`` instead (and at learning rate ``lr`` when given), and prints each run's best smoothed validation success (the
stop rule's), where it was reached and why training stopped, with the shipped row's beside them. Only the
validation episodes (two training rooms) are used: nothing here looks at the test rooms. Each run keeps its
training state under ``out/share-S-lr-R/`` and resumes from it when rerun; each takes 15–45 minutes on one
thread.
"""

import torch
from _common import Run

from ptzlab.paper.fig4 import driver
from ptzlab.paper.fig4 import long as fig4_long
from ptzlab.paper.results import load_fig4
from ptzlab.ptz.presets import CLASSROOM

run = Run(__file__)
torch.set_num_threads(run.get("threads", 1, int))
name = run.get("row", "30k_lstm_5_search_long")
shares = [float(s) for s in run.get("shares", "0.15").split(",")]
(spec,) = [s for s in fig4_long.long_specs() if s.name == name and s.panel == "c"] or [None]
if spec is None:
    raise SystemExit(f"row must be a *_search_long row of Figure 4, got {name!r}")
shipped = {r["name"]: r for r in load_fig4("assets/results/fig4.json")["policies"]}.get(name)
lr = run.get("lr", None, float) or fig4_long.read_lr_choice(
    "assets/results/" + fig4_long.LR_CHOICE_FILE
).get("chosen")
if lr is None:
    raise SystemExit(
        f"no learning-rate choice yet: python -m ptzlab fig4 --only {fig4_long.LR_ROW}"
    )


def best_of(train: dict) -> str:
    curve = train["curve"]
    best = max(curve, key=lambda p: p["val_success_mean"])
    return (
        f"best smoothed validation success {best['val_success_mean']:.3f} at epoch {best['epoch']:.1f}, "
        f"trained {curve[-1]['epoch']:.1f} epochs, stopped: {train['stopped']}"
    )


chosen = fig4_long.long_search_settings(
    spec, "assets/weights/policies"
)  # its *_search row's choice
if shipped is not None:
    run.say(f"{name} as shipped (share {chosen['share']:g}): {best_of(shipped['train'])}")
for share in shares:
    folder = run.out / f"share-{share:g}-lr-{lr:g}"
    fig = driver.start_run(
        CLASSROOM,
        [name],
        results_path=folder / "fig4.json",
        policies_dir=folder / "policies",
        encoders_dir=None,
        work_dir=folder / "work",
        seed=0,
        force=False,
        budget_override=None,
        load_data=None,
        progress=False,
        log=lambda line, share=share: run.say(f"  share {share:g}: {line}"),
    )
    search = {**chosen, "share": share}
    cfg = fig4_long.long_config(driver.train_config(spec, fig.budgets, fig.seed), lr, search)
    row = fig4_long.scratch_row(fig, spec, cfg, fig.policies_dir / f"{name}.pt", "experiment")
    train = driver.train_row(fig, row)
    run.say(f"{name} with share {share:g} at lr {lr:g}: {best_of(train)}")
    run.record({"row": name, "share": share, "lr": lr, "train": train})
