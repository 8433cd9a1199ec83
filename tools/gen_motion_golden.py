#!/usr/bin/python3
"""Golden SMPL forward kinematics for tests/motion/motion_test.cpp (run by hand:
/usr/bin/python3 tools/gen_motion_golden.py).

An independent implementation: scipy.spatial.transform.Rotation.from_rotvec for the rotations,
world rotations chained parent-first, joint 0 = pelvis rest + trans / scaling (REFERENCE.md §5,
smplx's convention). Inputs are seeded random poses (20 frames; joint angles up to ~1.2 rad, a few
frames with exact zero and tiny angles), written with the joints as float64 .npy files:
tests/data/motion/fk_{poses,trans,joints}.npy and fk_meta.json (scaling, versions, seed).
"""
import json, os, sys
import numpy as np
import scipy
from scipy.spatial.transform import Rotation

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "motion")
SEED = 20240601
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
OFFSETS = np.array([
    [0.0, 0.0, 0.0], [0.05858135, -0.08228004, -0.01766408], [-0.06030973, -0.09051332, -0.01354254],
    [0.00443945, 0.12440352, -0.03838522], [0.04345142, -0.38646945, 0.008037],
    [-0.04325663, -0.38368791, -0.00484304], [0.00448844, 0.1379564, 0.02682033],
    [-0.01479032, -0.42687458, -0.037428], [0.01905555, -0.4200455, -0.03456167],
    [-0.00226458, 0.05603239, 0.00285505], [0.04105436, -0.06028581, 0.12204243],
    [-0.03483987, -0.06210566, 0.13032329], [-0.0133902, 0.21163553, -0.03346758],
    [0.07170245, 0.11399969, -0.01889817], [-0.08295366, 0.11247234, -0.02370739],
    [0.01011321, 0.08893734, 0.05040987], [0.12292141, 0.04520509, -0.019046],
    [-0.11322832, 0.04685326, -0.00847207], [0.2553319, -0.01564902, -0.02294649],
    [-0.26012748, -0.01436928, -0.03126873], [0.26570925, 0.01269811, -0.00737473],
    [-0.26910836, 0.00679372, -0.00602676], [0.08669055, -0.01063603, -0.01559429],
    [-0.0887537, -0.00865157, -0.01010708]])
PELVIS = np.array([-0.00217368, -0.24078914, 0.02858379])


def fk(poses, trans, scaling):
    T = poses.shape[0]
    out = np.zeros((T, 24, 3))
    for t in range(T):
        rots = Rotation.from_rotvec(poses[t].reshape(24, 3)).as_matrix()
        world = [None] * 24
        for i in range(24):
            p = PARENTS[i]
            if p < 0:
                world[i] = rots[i]
                out[t, i] = PELVIS + trans[t] / scaling
            else:
                world[i] = world[p] @ rots[i]
                out[t, i] = out[t, p] + world[p] @ OFFSETS[i]
    return out


def main():
    rng = np.random.default_rng(SEED)
    T = 20
    poses = rng.uniform(-0.7, 0.7, size=(T, 72))
    poses[0] = 0.0                       # rest pose
    poses[1] = rng.normal(0, 1e-8, 72)  # tiny angles
    poses[2, :3] = [0.0, np.pi / 2, 0.0]  # root turned 90 degrees about y
    trans = rng.uniform(-50, 50, size=(T, 3))
    scaling = 93.77886
    joints = fk(poses, trans, scaling)
    os.makedirs(OUT, exist_ok=True)
    np.save(os.path.join(OUT, "fk_poses.npy"), poses)
    np.save(os.path.join(OUT, "fk_trans.npy"), trans)
    np.save(os.path.join(OUT, "fk_joints.npy"), joints)
    with open(os.path.join(OUT, "fk_meta.json"), "w") as f:
        json.dump({"generator": "tools/gen_motion_golden.py", "seed": SEED, "scaling": scaling,
                   "python": sys.version.split()[0], "numpy": np.__version__,
                   "scipy": scipy.__version__}, f, indent=1)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
