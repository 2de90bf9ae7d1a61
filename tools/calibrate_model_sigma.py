#!/usr/bin/env python3
"""Calibrate `[locate.model_sigma_px]` (config/locate.toml) from `experiment locate` runs.

The grasp covariance is the propagated one plus a per-shape model error: standard deviations
in the support plane and along its normal, in pixels of the left camera at the grasp point's
depth (src/perception/locate.rs, `LocateConfig::model_sigma_px`). This script picks, for each
shape, the two standard deviations that make the mean normalised error of each part that of
an honest covariance: 2 for the in-plane part (a chi-square with 2 degrees of freedom) and 1
for the height (1 degree of freedom). The two parts are independent: the in-plane model term
adds to the in-plane marginal only, the height term to the height variance only (to within the
fitted plane's tilt from the true one, which the runs' `up_in_left` is: under a degree). The
report gives the whole normalised error e^T C^-1 e with the calibrated model error too.
Objects that only a later attempt located (their output counts wide-patch, guided or
wide-search matches) form a group of their own, `later_attempt`, whose model error replaces
their shape's (`ModelSigma::later_attempt`); so do cones that their flank's pixels located
(`from_surface`: `ModelSigma::cone_surface`).

Usage:
  1. Run the chain with no model error on the development scenes, truth boxes:
       stereograsp experiment locate --scenes 120 --seed 9100000 --truth-boxes --no-ablations \\
         --config CONFIG_WITH_ZERO_MODEL_SIGMA --json dev.json
     (a copy of config/locate.toml whose [locate.model_sigma_px] entries are all [0.0, 0.0],
     saved in config/ so that its relative paths resolve)
     and the same on the validation scenes (--seed 9200000) into val.json.
  2. python3 tools/calibrate_model_sigma.py --fx 920 dev.json val.json [--check test.json]
     The runs given are calibrated on together (the means are set by their tails: the more
     objects the steadier). --fx is the left camera's focal length in pixels (the scene
     config's focal_length_px). --check reports the figures the calibrated values give on
     another run, also made with no model error.

Only the standard library is needed.
"""

import argparse
import json
import statistics
import sys

SHAPES = ("cylinder", "cone", "cube", "later_attempt", "cone_surface")

# The output's counts of matches that only a later attempt adds (or leaves out, as ambiguous):
# an object with any of them gets `later_attempt`'s model error in place of its shape's
# (`ModelSigma::later_attempt`).
LATER_MATCHES = ("wide_patch_matches", "guided_matches", "wide_search_matches", "ambiguous_matches")


def located(path):
    """(group, depth, e, C, up) of each located object with a covariance: the group is its
    shape, or `later_attempt` where a later attempt located it (LATER_MATCHES)."""
    with open(path) as f:
        report = json.load(f)
    out = []
    for o in report["objects"]:
        if o.get("outcome") != "located" or o.get("covariance_m2") is None:
            continue
        if o.get("error_in_left_m") is None or o.get("up_in_left") is None:
            sys.exit(f"{path}: object of scene {o['scene_seed']} has no error_in_left_m or up_in_left "
                     "(made by an older stereograsp?)")
        # depth_m is the truth's depth: the located one differs from it by millimetres.
        if o.get("from_surface"):
            group = "cone_surface"
        elif any((o.get(k) or 0) > 0 for k in LATER_MATCHES):
            group = "later_attempt"
        else:
            group = o["shape"]
        out.append((group, o["depth_m"], o["error_in_left_m"], o["covariance_m2"], o["up_in_left"]))
    if not out:
        sys.exit(f"{path}: no located objects")
    return out


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def mat_vec(m, v):
    return [dot(row, v) for row in m]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def normalised(v):
    n = dot(v, v) ** 0.5
    return [x / n for x in v]


def parts(obj, fx):
    """The in-plane error (2), its marginal covariance (2x2), the height error, its variance,
    and metres per pixel at the object's depth."""
    _, depth, e, c, up = obj
    u = normalised(up)
    b1 = cross(u, [1.0, 0.0, 0.0])
    if dot(b1, b1) < 1e-12:
        b1 = cross(u, [0.0, 1.0, 0.0])
    b1 = normalised(b1)
    b2 = cross(u, b1)
    basis = (b1, b2)
    ep = [dot(b, e) for b in basis]
    cp = [[dot(bi, mat_vec(c, bj)) for bj in basis] for bi in basis]
    h = dot(u, e)
    vh = dot(u, mat_vec(c, u))
    return ep, cp, h, vh, depth / fx


def planar_nees(ep, cp, extra):
    a, b, c, d = cp[0][0] + extra, cp[0][1], cp[1][0], cp[1][1] + extra
    det = a * d - b * c
    return (d * ep[0] ** 2 - (b + c) * ep[0] * ep[1] + a * ep[1] ** 2) / det


def solve3(c, e):
    """e^T c^-1 e for a symmetric positive definite 3x3 c (Cholesky)."""
    l00 = c[0][0] ** 0.5
    l10 = c[1][0] / l00
    l20 = c[2][0] / l00
    l11 = (c[1][1] - l10 * l10) ** 0.5
    l21 = (c[2][1] - l20 * l10) / l11
    l22 = (c[2][2] - l20 * l20 - l21 * l21) ** 0.5
    y0 = e[0] / l00
    y1 = (e[1] - l10 * y0) / l11
    y2 = (e[2] - l20 * y0 - l21 * y1) / l22
    return y0 * y0 + y1 * y1 + y2 * y2


def whole_nees(obj, fx, sigma):
    """e^T C^-1 e with the model error added: sp^2 (I - u u^T) + sh^2 u u^T, metres."""
    shape, depth, e, c, up = obj
    u = normalised(up)
    sp, sh = (s * depth / fx for s in sigma[shape])
    m = [
        [c[i][j] + sp * sp * ((1.0 if i == j else 0.0) - u[i] * u[j]) + sh * sh * u[i] * u[j] for j in range(3)]
        for i in range(3)
    ]
    return solve3(m, e)


def nees_parts(objs, fx, sigma):
    """Per object: (in-plane normalised error, height normalised error) with the model error
    `sigma[shape] = [planar_px, height_px]` added."""
    out = []
    for o in objs:
        ep, cp, h, vh, mpp = parts(o, fx)
        sp, sh = (s * mpp for s in sigma[o[0]])
        out.append((planar_nees(ep, cp, sp * sp), h * h / (vh + sh * sh)))
    return out


def solve(mean_of, target):
    """The smallest sigma >= 0 (pixels) whose mean normalised error is at most `target`."""
    if mean_of(0.0) <= target:
        return 0.0
    lo, hi = 0.0, 1.0
    while mean_of(hi) > target:
        hi *= 2.0
        if hi > 1e4:
            sys.exit("no model error reaches the target: a covariance is singular or an error huge")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if mean_of(mid) > target:
            lo = mid
        else:
            hi = mid
    return hi


def calibrate(objs, fx):
    sigma = {}
    for shape in SHAPES:
        mine = [o for o in objs if o[0] == shape]
        if not mine:
            sigma[shape] = [0.0, 0.0]
            continue
        pre = [parts(o, fx) for o in mine]
        planar = solve(
            lambda s: statistics.fmean(planar_nees(ep, cp, (s * mpp) ** 2) for ep, cp, _, _, mpp in pre), 2.0
        )
        height = solve(lambda s: statistics.fmean(h * h / (vh + (s * mpp) ** 2) for _, _, h, vh, mpp in pre), 1.0)
        # As written into the config.
        sigma[shape] = [round(planar, 2), round(height, 2)]
    return sigma


def report(label, objs, fx, sigma):
    q = nees_parts(objs, fx, sigma)
    whole = [whole_nees(o, fx, sigma) for o in objs]
    print(f"{label}:")
    for shape in SHAPES + ("all",):
        rows = [(p, h, w) for (p, h), w, o in zip(q, whole, objs) if shape == "all" or o[0] == shape]
        if not rows:
            continue
        print(
            f"  {shape:13s} {len(rows):4d} objects: e^T C^-1 e mean {statistics.fmean(w for _, _, w in rows):.2f} "
            f"median {statistics.median(w for _, _, w in rows):.2f} (in plane mean {statistics.fmean(p for p, _, _ in rows):.2f}, "
            f"height mean {statistics.fmean(h for _, h, _ in rows):.2f})"
        )
    # Depth bins: a model error that grows as it should leaves the normalised error flat.
    bins = [(0.0, 0.45), (0.45, 0.6), (0.6, 0.75), (0.75, 10.0)]
    cells = []
    for lo, hi in bins:
        w = [x for x, o in zip(whole, objs) if lo <= o[1] < hi]
        if w:
            cells.append(f"{lo:.2f}-{hi if hi < 10 else 'far'}: mean {statistics.fmean(w):.2f} ({len(w)})")
    print("  by depth (m): " + ", ".join(cells))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="experiment locate JSON files made with no model error")
    ap.add_argument("--fx", type=float, required=True, help="left focal length, pixels")
    ap.add_argument("--check", help="another such run to report the calibrated figures on")
    a = ap.parse_args()
    objs = [o for run in a.runs for o in located(run)]
    sigma = calibrate(objs, a.fx)
    print("[locate.model_sigma_px]   # [in the support plane, along its normal], pixels")
    for shape in SHAPES:
        print(f"{shape} = [{sigma[shape][0]}, {sigma[shape][1]}]")
    report(f"calibrated on {', '.join(a.runs)}", objs, a.fx, sigma)
    if a.check:
        report(f"checked on {a.check}", located(a.check), a.fx, sigma)


if __name__ == "__main__":
    main()
