#!/usr/bin/env bash
# Makes .whl-lean from .whl (fetch-wheels.sh's): the wheels a device call needs to import brax's
# MJX envs, 12 MB instead of 32, so that a forty-seed scaffold (28-34 MB of parts) and the
# 15 MB of tracked files fit the 64 MiB a call carries. Left out: mujoco_studio*, pyopengl,
# websockets, flask*, blinker, itsdangerous and tensorboardx, which neither `rail_jax.envs` nor
# brax's PPO imports, and mujoco_mjx's test_data (6.5 MB of its 7.3: models only its tests load).
#
#   bash ../shared/gpu/fetch-wheels.sh && bash experiments/lean_wheels.sh
set -eu
src=${1:-.whl}
dst=${2:-.whl-lean}
rm -rf "$dst" && mkdir -p "$dst"
ls "$src"/*.whl | grep -Ev 'mujoco_studio|pyopengl|websockets|flask|blinker|itsdangerous|tensorboardx' |
    xargs cp -t "$dst"
python3 - "$dst"/mujoco_mjx-*.whl <<'PY'
import os
import sys
import zipfile

cut = "mujoco/mjx/test_data/"
path = sys.argv[1]
with zipfile.ZipFile(path) as z:
    items = [(i, z.read(i)) for i in z.infolist() if not i.filename.startswith(cut)]
with zipfile.ZipFile(path + ".new", "w", zipfile.ZIP_DEFLATED) as z:
    for info, data in items:
        if info.filename.endswith(".dist-info/RECORD"):
            # pip installs what RECORD lists; drop the files no longer in the wheel
            data = b"".join(x for x in data.splitlines(True) if not x.startswith(cut.encode()))
        z.writestr(info, data)
os.replace(path + ".new", path)
PY
git rev-parse --git-dir >/dev/null 2>&1 && { grep -qxF "/$dst/" "$(git rev-parse --git-dir)/info/exclude" ||
    echo "/$dst/" >> "$(git rev-parse --git-dir)/info/exclude"; }
du -sh "$dst"
