"""volmapkins' C source (reports/export/linuxcnc_kins.py) compiled with the system's C compiler
against a stub of the HAL and kinematics API, and run through ctypes (fast: no LinuxCNC).

mutmut mutates Python functions only, and the module is one string of C; tests/test_linuxcnc.py
builds it with halcompile and runs it in the real LinuxCNC 2.9 (slow, needs LinuxCNC). This
holds the arithmetic against numpy: the inverse kinematics joint = C·(x, y, z) with the nine
parameters ``volmapkins.C_xx`` … ``C_zz`` row by row (identity by default), the forward
kinematics the solution of C·(x, y, z) = joint (numpy.linalg.solve), refused (−1) for a
singular C, the other six axes passed through, KINEMATICS_BOTH. The component's halcompile
preamble (up to ``;;``) and its ``#include "kinematics.h"`` are replaced by the stub below.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from reports.export.linuxcnc_kins import VOLMAPKINS_COMP

#: The HAL / kinematics declarations the component uses, as LinuxCNC 2.9's hal.h and
#: kinematics.h declare them (types reduced to what the code touches), and a parameter store.
STUB = r"""
#include <stdlib.h>
#include <string.h>
#include <stdarg.h>
#include <stdio.h>
typedef double hal_float_t;
typedef struct { double x, y, z; } PmCartesian;
typedef struct { PmCartesian tran; double a, b, c, u, v, w; } EmcPose;
typedef unsigned long KINEMATICS_FORWARD_FLAGS, KINEMATICS_INVERSE_FLAGS;
typedef enum { KINEMATICS_IDENTITY = 1, KINEMATICS_FORWARD_ONLY, KINEMATICS_INVERSE_ONLY,
               KINEMATICS_BOTH } KINEMATICS_TYPE;
#define HAL_RW 192
#define KINS_NOT_SWITCHABLE
#define EXPORT_SYMBOL(x)
int comp_id = 7;
static double *params[16];
static char names[16][64];
static int n_params = 0;
int hal_set_unready(int id) { return id == 7 ? 0 : -1; }
int hal_ready(int id) { return id == 7 ? 0 : -1; }
void *hal_malloc(long size) { return calloc(1, size); }
int hal_param_float_newf(int dir, double *p, int id, const char *fmt, ...) {
    va_list ap;
    if (dir != HAL_RW || id != 7 || n_params >= 16) return -1;
    va_start(ap, fmt); vsnprintf(names[n_params], 64, fmt, ap); va_end(ap);
    params[n_params++] = p;
    return 0;
}
int stub_count(void) { return n_params; }
const char *stub_name(int k) { return names[k]; }
double *stub_param(int k) { return params[k]; }
"""


class Pose(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("x", "y", "z", "a", "b", "c", "u", "v", "w")]


@pytest.fixture(scope="module")
def kins(tmp_path_factory) -> ctypes.CDLL:
    return build(VOLMAPKINS_COMP, tmp_path_factory.mktemp("kins"))


def build(source: str, where: Path) -> ctypes.CDLL:
    """The component's C body with the stub, as a shared library."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc, gcc): tests/test_linuxcnc.py builds it with halcompile")
    body = source.split("\n;;\n", 1)[1].replace('#include "kinematics.h"', "")
    (where / "kins.c").write_text(STUB + body, encoding="ascii")
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-o", str(where / "kins.so"),
                    str(where / "kins.c")], check=True, capture_output=True)
    lib = ctypes.CDLL(str(where / "kins.so"))
    lib.stub_name.restype = ctypes.c_char_p
    lib.stub_param.restype = ctypes.POINTER(ctypes.c_double)
    lib.kinematicsInverse.argtypes = [ctypes.POINTER(Pose), ctypes.POINTER(ctypes.c_double),
                                      ctypes.c_void_p, ctypes.c_void_p]
    lib.kinematicsForward.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.POINTER(Pose),
                                      ctypes.c_void_p, ctypes.c_void_p]
    return lib


def set_c(lib: ctypes.CDLL, c: np.ndarray) -> None:
    for k, v in enumerate(np.asarray(c, float).ravel()):
        lib.stub_param(k)[0] = v


def inverse(lib: ctypes.CDLL, pose) -> tuple[int, np.ndarray]:
    joints = (ctypes.c_double * 9)()
    rc = lib.kinematicsInverse(ctypes.byref(Pose(*pose)), joints, None, None)
    return rc, np.array(joints[:])


def forward(lib: ctypes.CDLL, joints) -> tuple[int, np.ndarray]:
    pose = Pose()
    rc = lib.kinematicsForward((ctypes.c_double * 9)(*joints), ctypes.byref(pose), None, None)
    return rc, np.array([getattr(pose, n) for n, _ in Pose._fields_])


def test_the_parameters_identity_by_default_and_both_kinematics(kins) -> None:
    """kinematicsType sets up the nine parameters once, named row by row, identity; both
    directions; C = I passes every axis through."""
    assert kins.kinematicsType() == 4  # KINEMATICS_BOTH
    assert kins.kinematicsType() == 4 and kins.stub_count() == 9
    assert [kins.stub_name(k).decode() for k in range(9)] == [
        f"volmapkins.C_{r}{c}" for r in "xyz" for c in "xyz"]
    assert [kins.stub_param(k)[0] for k in range(9)] == np.eye(3).ravel().tolist()
    pose = [10.0, -20.0, 30.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert inverse(kins, pose)[1].tolist() == pose
    assert forward(kins, pose)[1].tolist() == pose


def test_joint_is_c_times_the_position_and_forward_solves_it(kins) -> None:
    """joint = C·(x, y, z) with C_xy the (x, y) element; forward: numpy.linalg.solve(C, joint)
    to 1e-12 relative, for a squareness-like C and a general one; the rotary and UVW axes pass
    through both ways."""
    kins.kinematicsType()
    rng = np.random.default_rng(5)
    for c in (np.array([[1.0, -2e-5, 1e-5], [0.0, 1.0, -3e-5], [0.0, 0.0, 1.0]]),
              np.eye(3) + rng.normal(0.0, 0.3, (3, 3))):
        set_c(kins, c)
        for _ in range(5):
            pose = np.r_[rng.uniform(-1000.0, 1000.0, 3), rng.uniform(-180.0, 180.0, 6)]
            rc, joints = inverse(kins, pose)
            assert rc == 0
            assert joints[:3] == pytest.approx(c @ pose[:3], rel=1e-12, abs=1e-9)
            assert joints[3:].tolist() == pose[3:].tolist()
            rc, back = forward(kins, joints)
            assert rc == 0
            assert back[:3] == pytest.approx(np.linalg.solve(c, joints[:3]), rel=1e-12,
                                             abs=1e-9)
            assert back[:3] == pytest.approx(pose[:3], rel=1e-10, abs=1e-9)
            assert back[3:].tolist() == pose[3:].tolist()
    set_c(kins, np.eye(3))


def test_a_singular_matrix_is_refused_by_the_forward_kinematics(kins) -> None:
    kins.kinematicsType()
    set_c(kins, [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]])
    assert forward(kins, [1.0] * 9)[0] == -1
    set_c(kins, np.eye(3))
