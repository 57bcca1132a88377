#!/usr/bin/env bash
# Build the wheel, install it into a clean venv outside the repository and run the package
# from a temporary directory: the shipped configs must be found without the source tree.
#
# The clean venv gets the wheel only (--no-deps); the dependencies already installed in the
# project's .venv are made visible by a .pth file holding the path of its site-packages. A
# path line in a .pth file is only appended to sys.path: the .pth files inside that
# directory (the editable install's finder of dob-env among them) are not processed, and the
# script asserts that dob_env, train and agents are imported from the wheel.
#
# Usage: .ci/wheel_check.sh  (or make wheel-check); PY=... selects the building Python.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd -P)
PY=${PY:-$ROOT/.venv/bin/python}
start=$(date +%s)

TMP=$(mktemp -d "${TMPDIR:-/tmp}/dob-wheel-check.XXXXXX")
trap 'rm -rf "$TMP"' EXIT
case "$TMP" in "$ROOT"/*)
  echo "wheel-check: the temporary directory $TMP is inside the repository" >&2
  exit 1
  ;;
esac

step() { printf '\n== wheel-check: %s\n' "$*"; }

# 1. Build from a copy of the tree, so that no build/ or *.egg-info lands in the repository.
step "build the wheel"
mkdir "$TMP/src" "$TMP/dist" "$TMP/run"
if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  # tracked and untracked-but-not-ignored files: the working tree as it is
  git ls-files -z -co --exclude-standard | tar --null -T - -cf - | tar -xf - -C "$TMP/src"
else
  tar --exclude=./.venv --exclude=./.git --exclude=./out --exclude=./build -cf - . |
    tar -xf - -C "$TMP/src"
fi
"$PY" -m pip wheel --quiet --no-deps --no-build-isolation -w "$TMP/dist" "$TMP/src"
WHEEL=$(ls "$TMP"/dist/dob_env-*.whl)
echo "built $(basename "$WHEEL") ($(du -k "$WHEEL" | cut -f1) KiB)"

# 2. The wheel must hold every YAML file of configs/ and no test or benchmark module.
step "check the wheel's contents"
"$PY" - "$WHEEL" "$ROOT" <<'EOF'
import sys
import zipfile
from pathlib import Path

wheel, root = sys.argv[1], Path(sys.argv[2])
names = set(zipfile.ZipFile(wheel).namelist())
want = {
    "dob_env/_configs/" + p.relative_to(root / "configs").as_posix()
    for p in (root / "configs").rglob("*")
    if p.is_file() and p.suffix in (".yaml", ".yml", ".json", ".zip", ".npz", ".pkl")
}
models = root / "agents" / "models"
if models.is_dir():
    want |= {
        p.relative_to(root).as_posix()
        for p in models.rglob("*")
        if p.is_file() and p.suffix in (".zip", ".pkl", ".npz", ".yml", ".yaml", ".json")
    }
missing = sorted(want - names)
assert not missing, f"the wheel lacks {missing}"
assert "dob_env/resources.py" in names and "train/cli/__init__.py" in names
stray = sorted(n for n in names if n.startswith(("tests/", "benchmarks/", "configs/")))
assert not stray, f"the wheel holds {stray}"
print(f"{len(names)} files, {len(want)} config/model files, all present")
EOF

# 3. A clean venv outside the repository: the wheel, plus the project's dependencies.
step "install into a clean venv"
"$PY" -m venv --without-pip "$TMP/venv"
VPY=$TMP/venv/bin/python
"$PY" -m pip --python "$VPY" install --quiet --no-deps --no-index "$WHEEL"
SITE=$("$VPY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
DEPS=$("$PY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
echo "$DEPS" >"$SITE/zz_wheel_check_deps.pth"

cd "$TMP/run"
export MPLBACKEND=Agg
step "dob_env, train and agents come from the wheel"
"$VPY" - "$SITE" "$ROOT" <<'EOF'
import sys
from pathlib import Path

site, root = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
import agents
import dob_env
import train
from dob_env.resources import configs_root

for mod in (dob_env, train, agents):
    path = Path(mod.__file__).resolve()
    assert site in path.parents, f"{mod.__name__} imported from {path}, not from {site}"
configs = configs_root()
assert configs == site / "dob_env" / "_configs", f"configs found at {configs}, not in the wheel"
assert (configs / "scenarios" / "case2.yaml").is_file(), f"{configs} lacks scenarios/case2.yaml"
on_path = {Path(p or ".").resolve() for p in sys.path}
assert root not in on_path, f"the repository {root} is on sys.path"
print(f"dob_env {dob_env.__version__} from {Path(dob_env.__file__).parent}, configs {configs}")
EOF

step "dob simulate --scenario case2 --json"
"$TMP/venv/bin/dob" simulate --scenario case2 --json >simulate.json
"$VPY" - <<'EOF'
import json
import math

out = json.load(open("simulate.json"))
assert out["diverged"] is False and math.isfinite(out["rms_e"]), out
print(f"rms_e {out['rms_e']:.6g}, rms_u {out['rms_u']:.6g}, controller {out['controller']}")
EOF

step "gym.make of both envs with their defaults: reset and step"
"$VPY" - <<'EOF'
import gymnasium as gym
import numpy as np

import dob_env
from dob_env.envs import GAIN_ID, RESIDUAL_ID

for env_id in (RESIDUAL_ID, GAIN_ID):
    env = gym.make(env_id)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs), (env_id, obs)
    obs, reward, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, np.float32))
    assert np.isfinite(reward) and env.observation_space.contains(obs), (env_id, reward)
    print(f"{env_id}: obs {obs.shape}, reward {reward:.6g}, terminated {terminated}")
    env.close()
EOF

step "dob reproduce --stored --methods none --no-plots"
"$TMP/venv/bin/dob" reproduce --out "$TMP/run/reproduce" --stored --methods none --no-plots --quiet
test -s "$TMP/run/reproduce/report.md"
echo "report: $(wc -l <"$TMP/run/reproduce/report.md") lines"

printf '\nwheel-check: passed in %ss\n' "$(($(date +%s) - start))"
