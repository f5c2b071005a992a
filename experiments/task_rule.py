"""Why the navigation test has its task rule: the goal view must look into open space.

    python experiments/task_rule.py [per_room=30] [out=DIR]

On the five test rooms, draws the navigation test's episodes twice with the same seed: with the task rule
(a goal's centre ray meets a wall or obstacle at >= 1.5 m, ``ptzlab.navigation.episodes.GOAL_CLEARANCE_M``) and
without it (``clearance=0``: goals may face a wall at arm's length). For each set it prints the draws the
rule rejected, the zoom of each goal in its start view once the agent faces it
(``ptzlab.world.ptz_geometry.start_facing_zoom``: the share below the crop protocol's 0.5) and the success of
three rules on a perfect encoder's answers (``OraclePTZPolicy``) with goals of any size and with goals
below zoom 0.5 read as "no overlap", as an encoder trained by the protocol would answer. No learning; about
a minute.
"""

import numpy as np
from _common import Run

from ptzlab import navigation
from ptzlab.navigation import OraclePTZPolicy
from ptzlab.world import start_facing_zoom

run = Run(__file__)
per_room = run.get("per_room", 30, int)
for clearance in (navigation.GOAL_CLEARANCE_M, 0.0):
    episodes, stats = navigation.make_episodes(
        per_room=per_room, seed=0, clearance=clearance, return_stats=True
    )
    z = start_facing_zoom(episodes)
    rec = {
        "clearance_m": clearance,
        "episodes": len(episodes),
        **stats.summary(),
        "zoom_below_half": float((z < 0.5).mean()),
        "zoom_median": float(np.median(z)),
    }
    for name, min_zoom in (("rules_any_zoom", 0.0), ("rules_protocol_zoom", 0.5)):
        s = navigation.evaluate(OraclePTZPolicy(episodes, min_zoom=min_zoom), episodes).summary()
        rec[name] = {"success": s["success"], "ci95": s["ci95"]}
    run.record(rec)
    run.say(
        f"clearance {clearance:.1f} m: {rec['accepted']} of {rec['draws']} draws kept "
        f"(rejected {rec['rejected']}); start-view zoom median {rec['zoom_median']:.2f}, "
        f"{rec['zoom_below_half']:.0%} below 0.5; rules on a perfect encoder: any zoom "
        f"{rec['rules_any_zoom']['success']:.2f} {np.round(rec['rules_any_zoom']['ci95'], 2).tolist()}, "
        f"zoom >= 0.5 {rec['rules_protocol_zoom']['success']:.2f} "
        f"{np.round(rec['rules_protocol_zoom']['ci95'], 2).tolist()}"
    )
