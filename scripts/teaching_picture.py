"""The picture on the docs' teaching page: frames of one DropoutDAgger rollout on the Dubins
room, who acted drawn on each (the same frames `dropdagger demo --video` animates).

    python scripts/teaching_picture.py            # writes docs/images/handover.png
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dropdagger import experts, rules  # noqa: E402
from dropdagger.results import animation
from dropdagger.loop import dagger
from dropdagger.novice import NoviceConfig  # noqa: E402


def main(out: Path = ROOT / "docs" / "images" / "handover.png", seed: int = 0, panels: int = 4) -> Path:
    config = dagger.DaggerConfig(epochs=4, episodes=8, eval_episodes=2,
                                 novice=NoviceConfig(train_steps=100, warm_start=True))
    expert, rule = experts.load("dubins_room"), rules.DropoutDAgger(tau=0.3, p=0.6)
    with tempfile.TemporaryDirectory() as tmp:
        dagger.run("dubins_room/exit", expert, rule, config, seed=seed, out=tmp)
        novice = dagger.load_run(tmp)["novice"]
    # Of a few episodes, the one where the novice drives most; frames where the driver changes.
    episodes = [animation.record("dubins_room/exit", expert, novice, rule, seed=seed + k, epoch=config.epochs,
                                 size=(300, 400)) for k in range(6)]
    novice_drives = [[tuple(f[0, 0]) == animation.NOVICE_RGB for f in frames] for frames in episodes]
    best = max(range(len(episodes)), key=lambda k: sum(novice_drives[k]))
    frames, drives = episodes[best], novice_drives[best]
    changes = [i for i in range(1, len(frames)) if drives[i] != drives[i - 1]]
    picks = {0, *changes[: panels - 2], len(frames) - 1}
    for i in range(panels):  # fill up with evenly spaced frames
        if len(picks) < panels:
            picks.add(round(i * (len(frames) - 1) / (panels - 1)))
    picks = sorted(picks)
    cols = 2 if len(picks) > 2 else len(picks)  # two frames to a row: legible on a page 900 px wide
    rows = -(-len(picks) // cols)
    height, width = frames[0].shape[:2]
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows * height / width), squeeze=False)
    for ax in axes.ravel()[len(picks):]:
        ax.set_axis_off()
    for ax, i in zip(axes.ravel(), picks):
        ax.imshow(frames[i])
        ax.set_axis_off()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    print(out)
    return out


if __name__ == "__main__":
    main()
