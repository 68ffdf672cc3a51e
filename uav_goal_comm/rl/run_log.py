"""What a training run leaves beside its checkpoint: CSV log, TensorBoard events, a PNG.

For a log path ``<dir>/<run>.csv``:

- ``<dir>/<run>.csv``: one row per log interval (``trainer.LOG_FIELDS``);
- ``<dir>/tb/<run>/events.out.tfevents.*``: the same scalars for TensorBoard
  (``torch.utils.tensorboard.SummaryWriter``), keys namespaced as CleanRL does
  (``charts/``, ``losses/``, ``eval/``), step = environment steps (CleanRL's
  ``global_step``); view with ``tensorboard --logdir <dir>/tb``;
- ``<dir>/<run>.png``: the run's curves (matplotlib), written when training ends.

A new run with the same path replaces all three (old event files are removed, as the CSV is
overwritten), so a TensorBoard run never mixes two trainings.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

#: CSV column -> TensorBoard tag (columns not listed keep their own, already namespaced, name)
TB_TAGS = {'updates': 'charts/updates', 'wall_s': 'charts/wall_s', 'epsilon': 'charts/epsilon'}
#: CSV columns that are the x axis, not a scalar to plot
_STEP_FIELD = 'env_steps'


def tensorboard_dir(log_csv: str | Path) -> Path:
    """The TensorBoard run directory of the CSV log ``log_csv``."""
    log_csv = Path(log_csv)
    return log_csv.parent / 'tb' / log_csv.stem


def curves_png(log_csv: str | Path) -> Path:
    """The PNG of the CSV log ``log_csv``."""
    return Path(log_csv).with_suffix('.png')


class RunLog:
    """CSV rows and TensorBoard scalars of one training run, written as they come."""

    def __init__(self, log_csv: str | Path, fields: tuple[str, ...], title: str = ''):
        from torch.utils.tensorboard import SummaryWriter
        self.path = Path(log_csv)
        self.fields = tuple(fields)
        self.title = title or self.path.stem
        self.rows: list[dict] = []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tb_dir = tensorboard_dir(self.path)
        tb_dir.mkdir(parents=True, exist_ok=True)
        for old in tb_dir.glob('events.out.tfevents.*'):
            old.unlink()
        self._file = self.path.open('w', newline='')
        self._csv = csv.DictWriter(self._file, fieldnames=self.fields)
        self._csv.writeheader()
        self._tb = SummaryWriter(log_dir=str(tb_dir))

    def write(self, row: dict, extra_scalars: dict[str, float] | None = None) -> None:
        """One log row: a CSV line, and a TensorBoard scalar per numeric field.

        ``extra_scalars`` go to TensorBoard only (e.g. the learning rate).
        """
        self._csv.writerow(row)
        self._file.flush()
        step = int(row[_STEP_FIELD])
        scalars = {TB_TAGS.get(k, k): v for k, v in row.items() if k != _STEP_FIELD}
        scalars.update(extra_scalars or {})
        for tag, value in scalars.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) \
                    and math.isfinite(value):
                self._tb.add_scalar(tag, value, step)
        self._tb.flush()
        self.rows.append(dict(row))

    def close(self) -> None:
        self._file.close()
        self._tb.close()

    def plot(self) -> Path:
        """Write the run's curves to :func:`curves_png` and return its path."""
        path = curves_png(self.path)
        plot_training_curves(self.rows, path, self.title)
        return path


def _series(rows, key):
    pts = [(r[_STEP_FIELD], r[key]) for r in rows
           if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return [p[0] for p in pts], [p[1] for p in pts]


def plot_training_curves(rows: list[dict], path: str | Path, title: str) -> None:
    """Four panels against environment steps: validation success, rewards, TD loss, Q/eps."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    ax = axes[0, 0]
    x, y = _series(rows, 'eval/success')
    if x:
        _, ci = _series(rows, 'eval/success_ci95')
        ax.errorbar(x, y, yerr=ci if len(ci) == len(y) else None, marker='o', capsize=3,
                    color='tab:red')
        ax.set_ylim(0, 1.02)
    else:
        ax.text(0.5, 0.5, 'no periodic evaluation\n(eval_interval = 0)', ha='center',
                va='center', transform=ax.transAxes, color='0.4')
    ax.set_title('eval/success (validation seed)', fontsize=9)
    ax = axes[0, 1]
    for key, color in (('charts/train_reward', 'tab:blue'), ('eval/reward', 'tab:red')):
        x, y = _series(rows, key)
        if x:
            ax.plot(x, y, marker='.', color=color, label=key)
    ax.set_title('mean reward per TTI', fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[1, 0]
    x, y = _series(rows, 'losses/td_loss')
    ax.plot(x, y, marker='.', color='tab:purple')
    if y and min(y) > 0:
        ax.set_yscale('log')
    ax.set_title('losses/td_loss (Huber)', fontsize=9)
    ax = axes[1, 1]
    x, y = _series(rows, 'losses/q_mean')
    ax.plot(x, y, marker='.', color='tab:green', label='losses/q_mean')
    ax.set_title('losses/q_mean and epsilon', fontsize=9)
    twin = ax.twinx()
    x, y = _series(rows, 'epsilon')
    twin.plot(x, y, color='0.5', linestyle='--', label='epsilon')
    twin.set_ylim(0, 1.02)
    for ax in axes[1]:
        ax.set_xlabel('environment steps (transitions)')
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
