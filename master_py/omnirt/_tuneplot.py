"""characterize's plot: per wheel, the measured mean speed of each report period against what
the fitted model predicts from the period before (``Fit.predict``, the fit's own one-step
prediction) and the duty it was driven with: to a PNG (matplotlib, no display needed), and the
same series to rerun (``--rerun``: a viewer, or an .rrd file)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .robot import RobotConfig
from .sysid import Fit, Sample

__all__ = ["plot_fits", "rerun_fits"]


def plot_fits(path: Path, cfg: RobotConfig, data: dict[int, list[Sample]], fits: dict[int, Fit | str]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(data), 1, figsize=(10, 3 * len(data)), squeeze=False, sharex=False)
    for ax, (n, xs) in zip(axes[:, 0], data.items()):
        t = [b.t - xs[0].t for b in xs[1:]] if xs else []
        v = [(b.position - a.position) / (b.t - a.t) for a, b in zip(xs, xs[1:])]
        ax.plot(t, v, lw=0.8, label="measured (mean over each report period)")
        f = fits.get(n)
        if isinstance(f, Fit) and len(v) > 1:
            tp, _, pred = f.predict(xs)
            ax.plot([x - xs[0].t for x in tp], pred, lw=0.8, ls="--",
                    label=f"model: kS {f.ks:.4f}, kV {f.kv:.5f}, kA {f.ka:.2e} (R² {f.r2:.4f})")
            title = f"wheel {n} ({cfg.wheels[n - 1].name})"
        else:
            title = f"wheel {n} ({cfg.wheels[n - 1].name}): {f}" if f else f"wheel {n}"
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("rad/s")
        duty_ax = ax.twinx()
        duty_ax.plot(t, [b.duty for b in xs[1:]], lw=0.6, color="grey", alpha=0.6)
        duty_ax.set_ylabel("duty")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("s")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def rerun_fits(where: str, cfg: RobotConfig, data: dict[int, list[Sample]], fits: dict[int, Fit | str]) -> None:
    """The plot's series to rerun: ``where`` a viewer's gRPC URL (rerun+http://HOST:PORT/proxy) or
    an .rrd file. Per wheel ``characterize/wheel/<n>/``: ``measured`` and ``duty`` at every report
    period, ``model`` (the one-period prediction) where the fit was accepted, on the timeline
    ``robot_time`` (the reports' stamps)."""
    import numpy as np
    import rerun as rr

    rec = rr.RecordingStream(application_id="omnirt-characterize", recording_id=f"{cfg.name}-characterize")
    if where.endswith(".rrd"):
        rec.save(where)
    else:
        rec.connect_grpc(where)
    def send(path: str, t: Sequence[float], values: Sequence[float]) -> None:
        ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
        rec.send_columns(path, indexes=[rr.TimeColumn("robot_time", duration=ns.astype("timedelta64[ns]"))],
                         columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))

    for n, xs in data.items():
        if len(xs) < 3:
            continue
        base = f"characterize/wheel/{n}"
        t = [b.t for b in xs[2:]]
        send(f"{base}/measured", t, [(b.position - a.position) / (b.t - a.t) for a, b in zip(xs[1:], xs[2:])])
        send(f"{base}/duty", t, [b.duty for b in xs[2:]])
        f = fits.get(n)
        if isinstance(f, Fit):
            tp, _, pred = f.predict(xs)
            send(f"{base}/model", tp, pred)
    rec.flush(timeout_sec=10.0)
    rec.disconnect()
