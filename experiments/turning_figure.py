"""Which way a bias and m turn a fin and a chain: measured, and drawn for docs/turning.md.

Measures, at a bias of +-B deg and at m = 1.5 and 1/1.5:

* the serial fish ``carangiform4`` swimming free (``diffgait.multibody``): its heading rate
  (rad/s, + counter-clockwise seen from above: a left turn) and speed;
* the fin robots ``knifefish8`` and ``manta`` (the surrogate, ``diffgait.hydro``): the yaw
  moment about +z (N m, + turns the heading counter-clockwise: left) and the side force.

Draws ``docs/turning.png`` (``--figure``): the user frame seen from above, a chain bent by a
positive bias (its tail to the right, it turns right) and by a negative one, and writes the
numbers to ``results/turning.json`` with a short table. ``--quick``: the chain alone.

    python experiments/turning_figure.py [--quick] [--out results] [--figure docs/turning.png]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from diffgait import chain, hydro, multibody, robots  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def measure(bias_deg: float, quick: bool) -> dict:
    fish = robots.get_preset("carangiform4")
    b = math.radians(bias_deg)
    out = {"chain": {}, "fins": {}}
    for label, kw in ((f"bias {bias_deg:+g} deg", dict(bias=b)), (f"bias {-bias_deg:+g} deg", dict(bias=-b)),
                      ("m = 1.5", dict(m=1.5, harmonics=3)), ("m = 1/1.5", dict(m=1 / 1.5, harmonics=3))):
        r = multibody.swim_gait(fish, fish.gait_params(**kw))
        out["chain"][label] = {"heading_rate_rad_s": float(r.heading_rate), "speed_m_s": float(r.speed)}
    if quick:
        return out
    for name in ("knifefish8", "manta"):
        fin = robots.get_preset(name)
        out["fins"][name] = {}
        for label, kw in ((f"bias {bias_deg:+g} deg", dict(bias=b)), (f"bias {-bias_deg:+g} deg", dict(bias=-b)),
                          ("m = 1.5", dict(m=1.5, harmonics=3)), ("m = 1/1.5", dict(m=1 / 1.5, harmonics=3))):
            perf = hydro.evaluate(fin, fin.gait_params(**kw))
            out["fins"][name][label] = {"yaw_moment_N_m": float(perf.yaw_moment), "lateral_N": float(perf.lateral)}
    return out


def _body(preset, params):
    """The chain's mean posture over a period (its joints' mean angles: the bias, and what the wave
    adds), as points from the nose (x the swimming direction, y the robot's left), m."""
    ch = chain.preset_chain(preset)
    q = np.asarray(chain.chain_harmonics(ch, params, 1, samples=32).mean)
    # diffgait's body frame runs nose to tail with +y the robot's right; the page's x is the
    # swimming direction and its y the robot's left, so both axes flip
    pts = np.asarray(chain.forward_kinematics(q, np.asarray(ch.link_lengths), np.asarray([ch.base, 0.0])))
    return -np.concatenate([[[0.0, 0.0]], pts])


def figure(path: Path, bias_deg: float, numbers: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    fish = robots.get_preset("carangiform4")
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8))
    ax = axes[0]
    ax.annotate("", (0.9, 0), (0, 0), arrowprops=dict(arrowstyle="->", lw=2))
    ax.annotate("", (0, 0.9), (0, 0), arrowprops=dict(arrowstyle="->", lw=2))
    ax.text(0.92, -0.08, "+x: swimming", fontsize=9)
    ax.text(0.04, 0.92, "+y: its left", fontsize=9)
    ax.add_patch(FancyArrowPatch((0.55, 0.15), (0.15, 0.55), connectionstyle="arc3,rad=0.4", arrowstyle="->",
                                 mutation_scale=15, lw=1.5, color="tab:green"))
    ax.text(0.45, 0.45, "left = counter-clockwise\n= heading rate > 0\n(--turn left)", color="tab:green", fontsize=9)
    ax.set_title("seen from above (+z up)", fontsize=10)
    for a in axes:
        a.set_aspect("equal")
        a.axis("off")
    ax.set_xlim(-0.2, 1.5)
    ax.set_ylim(-0.3, 1.1)
    for ax, sign, colour in ((axes[1], 1.0, "tab:red"), (axes[2], -1.0, "tab:blue")):
        b = sign * bias_deg
        p = fish.gait_params(bias=math.radians(b))
        pts = _body(fish, p)
        pts = pts - pts[0]
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=colour, lw=3, ms=4)
        ax.plot([0.0], [0.0], "ko", ms=6)
        rate = numbers["chain"][f"bias {b:+g} deg"]["heading_rate_rad_s"]
        way = "left" if rate > 0 else "right"
        ax.add_patch(FancyArrowPatch((0.04, 0.0), (0.12, 0.06 * np.sign(rate)), connectionstyle=f"arc3,rad={0.3 * np.sign(rate)}",
                                     arrowstyle="->", mutation_scale=15, lw=1.5, color=colour))
        ax.set_title(f"chain's mean posture, bias {b:+g} deg:\ntail to its {'right' if b > 0 else 'left'}, "
                     f"turns {way} ({rate:+.3f} rad/s)", fontsize=10)
        ax.set_xlim(pts[:, 0].min() - 0.03, 0.16)
        ax.set_ylim(-0.15, 0.15)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the chain alone")
    ap.add_argument("--out", default=str(ROOT / "results"), help="folder for turning.json")
    ap.add_argument("--figure", default=None, help="where to draw the picture (e.g. docs/turning.png)")
    ap.add_argument("--bias-deg", type=float, default=5.0)
    args = ap.parse_args(argv)
    numbers = measure(args.bias_deg, args.quick)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "turning.json").write_text(json.dumps(numbers, indent=1) + "\n")
    print("chain (carangiform4, multibody): heading rate rad/s (+ left), speed m/s")
    for k, v in numbers["chain"].items():
        print(f"  {k:14s} {v['heading_rate_rad_s']:+.4f}  {v['speed_m_s']:.4f}")
    for name, rows in numbers["fins"].items():
        print(f"fin {name} (surrogate): yaw moment N m (+ left), side force N (+y: its right)")
        for k, v in rows.items():
            print(f"  {k:14s} {v['yaw_moment_N_m']:+.3e}  {v['lateral_N']:+.3e}")
    if args.figure:
        figure(Path(args.figure), args.bias_deg, numbers)


if __name__ == "__main__":
    main()
