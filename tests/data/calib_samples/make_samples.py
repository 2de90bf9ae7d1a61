#!/usr/bin/env python3
"""Writes the hand-made calibration samples of this folder (see README.md).

Plain Python (no numpy), independent of the Rust code it tests: the rig is chosen here, E, F and
the Bouguet rectification (OpenCV stereoRectify's rotations, with a hand-picked rectified K) are
computed here, and each format is printed in the layout its own tools write.

    python3 tests/data/calib_samples/make_samples.py
"""
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))

W, H = 640, 480
K1 = [[534.8, 0.0, 335.7], [0.0, 535.1, 240.6], [0.0, 0.0, 1.0]]
D1 = [-0.28, 0.09, 0.0012, -0.0003, 0.0]
K2 = [[536.2, 0.0, 334.5], [0.0, 536.0, 242.1], [0.0, 0.0, 1.0]]
D2 = [-0.27, 0.08, -0.0007, 0.0004, 0.01]
# right_from_left: p_right = R p_left + T. Rodrigues vector: the right camera toed in by 2 degrees.
OM = [0.004, 0.035, -0.002]
T = [-0.1198, 0.0011, 0.0021]
# Rectified camera (as stereoRectify would choose with some alpha), shared by both sides.
FC, CX, CY = 510.0, 320.0, 240.0


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def matvec(a, v):
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def inverse(a):
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = a
    det = a11 * (a22 * a33 - a23 * a32) - a12 * (a21 * a33 - a23 * a31) + a13 * (a21 * a32 - a22 * a31)
    cof = [
        [a22 * a33 - a23 * a32, a13 * a32 - a12 * a33, a12 * a23 - a13 * a22],
        [a23 * a31 - a21 * a33, a11 * a33 - a13 * a31, a13 * a21 - a11 * a23],
        [a21 * a32 - a22 * a31, a12 * a31 - a11 * a32, a11 * a22 - a12 * a21],
    ]
    return [[c / det for c in row] for row in cof]


def rodrigues(v):
    theta = math.sqrt(sum(x * x for x in v))
    if theta == 0.0:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    kx, ky, kz = (x / theta for x in v)
    c, s, C = math.cos(theta), math.sin(theta), 1.0 - math.cos(theta)
    return [
        [c + kx * kx * C, kx * ky * C - kz * s, kx * kz * C + ky * s],
        [ky * kx * C + kz * s, c + ky * ky * C, ky * kz * C - kx * s],
        [kz * kx * C - ky * s, kz * ky * C + kx * s, c + kz * kz * C],
    ]


def skew(t):
    return [[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]


def quaternion_xyzw(r):
    # Shepperd's method; w >= 0.
    tr = r[0][0] + r[1][1] + r[2][2]
    w = math.sqrt(max(0.0, 1.0 + tr)) / 2.0
    x = (r[2][1] - r[1][2]) / (4.0 * w)
    y = (r[0][2] - r[2][0]) / (4.0 * w)
    z = (r[1][0] - r[0][1]) / (4.0 * w)
    return [x, y, z, w]


R = rodrigues(OM)
E = matmul(skew(T), R)
F = matmul(matmul(transpose(inverse(K2)), E), inverse(K1))
F = [[v / F[2][2] for v in row] for row in F]  # stereoCalibrate scales F so that F[2][2] = 1

# Bouguet (OpenCV stereoRectify): half the rotation each way, then the baseline onto x.
r_r = rodrigues([-x / 2.0 for x in OM])
t = matvec(r_r, T)
c = t[0]
uu = [1.0 if c > 0 else -1.0, 0.0, 0.0]
ww = [t[1] * uu[2] - t[2] * uu[1], t[2] * uu[0] - t[0] * uu[2], t[0] * uu[1] - t[1] * uu[0]]
nw = math.sqrt(sum(x * x for x in ww))
nt = math.sqrt(sum(x * x for x in t))
wR = rodrigues([x * math.acos(abs(c) / nt) / nw for x in ww])
R1 = matmul(wR, transpose(r_r))
R2 = matmul(wR, r_r)
t_rect = matvec(R2, T)
KR = [[FC, 0.0, CX], [0.0, FC, CY], [0.0, 0.0, 1.0]]
P1 = [[FC, 0.0, CX, 0.0], [0.0, FC, CY, 0.0], [0.0, 0.0, 1.0, 0.0]]
col = matvec(KR, t_rect)
P2 = [[FC, 0.0, CX, col[0]], [0.0, FC, CY, col[1]], [0.0, 0.0, 1.0, col[2]]]
Q = [[1.0, 0.0, 0.0, -CX], [0.0, 1.0, 0.0, -CY], [0.0, 0.0, 0.0, FC], [0.0, 0.0, -1.0 / t_rect[0], 0.0]]


def cv_number(v):
    """OpenCV's icvDoubleToString: whole numbers as '3.', others as %.16e."""
    if v == int(v) and abs(v) < 1e15:
        return "%d." % int(v)
    return "%.16e" % v


def cv_matrix(name, m):
    rows, cols = len(m), len(m[0])
    items = [cv_number(v) for row in m for v in row]
    lines, line = [], "   data: [ "
    for i, item in enumerate(items):
        item += " ]" if i == len(items) - 1 else ","
        if len(line) + len(item) > 72 and line != "   data: [ ":
            lines.append(line.rstrip())
            line = "       "
        line += item + " "
    lines.append(line.rstrip())
    return "%s: !!opencv-matrix\n   rows: %d\n   cols: %d\n   dt: d\n%s\n" % (name, rows, cols, "\n".join(lines))


def write(name, text):
    path = os.path.join(HERE, name)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(text)


# 1. OpenCV: one file as stereoCalibrate + stereoRectify results are usually saved, with imageSize.
write(
    "opencv_stereo.yml",
    "%YAML:1.0\n---\ncalibration_time: \"Fri 12 Dec 2025 07:00:00 UTC\"\nimageSize: [ 640, 480 ]\n"
    + cv_matrix("M1", K1)
    + cv_matrix("D1", [D1])
    + cv_matrix("M2", K2)
    + cv_matrix("D2", [D2])
    + cv_matrix("R", R)
    + cv_matrix("T", [[v] for v in T])
    + cv_matrix("E", E)
    + cv_matrix("F", F)
    + cv_matrix("R1", R1)
    + cv_matrix("R2", R2)
    + cv_matrix("P1", P1)
    + cv_matrix("P2", P2)
    + cv_matrix("Q", Q)
    + "rms: 3.1200000000000000e-01\n",
)

# 2. OpenCV: the extrinsics.yml that OpenCV's stereo_calib sample writes beside intrinsics.yml
# (R T R1 R2 P1 P2 Q, no image size), for the cameras of tests/data/opencv_stereo_chessboard.
write(
    "opencv_extrinsics.yml",
    "%YAML:1.0\n"
    + cv_matrix("R", R)
    + cv_matrix("T", [[v] for v in T])
    + cv_matrix("R1", R1)
    + cv_matrix("R2", R2)
    + cv_matrix("P1", P1)
    + cv_matrix("P2", P2)
    + cv_matrix("Q", Q),
)


# 3. ROS camera_info pair, in camera_calibration's layout (its tarball has left.yaml, right.yaml).
def ros(name, k, d, r, p):
    flat = lambda m: ", ".join(repr(float(v)) for row in m for v in row)
    return (
        "image_width: %d\nimage_height: %d\ncamera_name: %s\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [%s]\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [%s]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [%s]\n"
        "projection_matrix:\n  rows: 3\n  cols: 4\n  data: [%s]\n"
    ) % (W, H, name, flat(k), flat([d]), flat(r), flat(p))


write("ros_pair/left.yaml", ros("narrow_stereo/left", K1, D1, R1, P1))
write("ros_pair/right.yaml", ros("narrow_stereo/right", K2, D2, R2, P2))

# 4. The project's TOML, same rig.
q = quaternion_xyzw(R)
write(
    "rig.toml",
    "# Hand-made sample: the rig of opencv_stereo.yml and ros_pair/.\n"
    'format = "stereograsp-rig"\nversion = 1\nimage_size_px = [%d, %d]\n\n' % (W, H)
    + "[left]\nfx_px = %r\nfy_px = %r\ncx_px = %r\ncy_px = %r\ndistortion = [%s]\n\n"
    % (K1[0][0], K1[1][1], K1[0][2], K1[1][2], ", ".join(repr(v) for v in D1))
    + "[right]\nfx_px = %r\nfy_px = %r\ncx_px = %r\ncy_px = %r\ndistortion = [%s]\n\n"
    % (K2[0][0], K2[1][1], K2[0][2], K2[1][2], ", ".join(repr(v) for v in D2))
    + "[right_from_left]\ntranslation_m = [%s]\nquaternion_xyzw = [%s]\n"
    % (", ".join(repr(v) for v in T), ", ".join(repr(v) for v in q)),
)

# 5. Middlebury 2014 layout (made-up numbers, not a real scene): doffs = cx1 - cx0.
write(
    "middlebury_calib.txt",
    "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n"
    "cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n"
    "doffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\nisint=0\n"
    "vmin=31\nvmax=257\ndyavg=0.918\ndymax=1.516\n",
)

# 6. ETH3D two-view layout (made-up numbers): identical cameras, doffs = 0.
write(
    "eth3d_calib.txt",
    "cam0=[541.764 0 553.869; 0 541.764 232.396; 0 0 1]\n"
    "cam1=[541.764 0 553.869; 0 541.764 232.396; 0 0 1]\n"
    "doffs=0\nbaseline=60.0114\nwidth=942\nheight=489\nndisp=64\nisint=0\nvmin=0\nvmax=0\n"
    "dyavg=0\ndymax=0\n",
)

# What the tests compare against, printed for the README.
print("T =", T, "|T| =", math.sqrt(sum(v * v for v in T)))
print("R =", R)
print("quaternion_xyzw =", q)
print("t_rect =", t_rect)
