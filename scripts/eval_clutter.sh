#!/usr/bin/env bash
# The find-in-clutter rows of docs/results.md (issue 18), remade from nothing:
#
#   scripts/eval_clutter.sh sets  WORK NAME BASE   # fresh sets NAME_* with seeds BASE1..BASE5
#   scripts/eval_clutter.sh dev   WORK             # the development sets dev_* (TRAIN half, ids 101-106)
#   scripts/eval_clutter.sh banks WORK BANKS NAME  # level-0 banks of the parts of NAME_tabletop, calibrated
#   scripts/eval_clutter.sh run   WORK BANKS NAME TAG [estimate options...]
#   scripts/eval_clutter.sh table WORK NAME TAG [TAG...]
#
# `sets` synthesises, from the TEST half of ../shared/data/parts (never trained or tuned
# on), the five sets of a round of fresh test sets as sessions 17-23 made them: a
# tabletop (seed BASE1, 10 scenes x 2 images), a pile in a tray (BASE2, 6 x 2, with the
# taught empty tray), empty tables and trays (BASE3, 10 x 1), parts that are not
# configured (the TRAIN half as ids 101-106, BASE4, 10 x 1), T-LESS parts 02, 08, 11, 19,
# 23, 26 as ids 301-306 (BASE5, 10 x 1), and the five real frames of
# ../shared/data/rgbd_real as one BOP scene (no configured part is in them). Choose a
# BASE never used before (docs/results.md names the sets seen so far) and make the sets
# after the decision they are to test, not before.
#
# `dev` makes a development tabletop (seed 721, 6 scenes x 2 images) and pile (762, 4 x 2,
# with the taught tray) of the TRAIN half as ids 101-106: the sets settings are chosen on.
#
# `banks` builds a level-0 x 12 bank (384 templates) of each part of NAME_tabletop's
# models (the ten test parts, or the development parts) and calibrates
# its acceptance (`dcspose calibrate accept`, the defaults; docs/calibration.md); parts
# whose bank and calibration exist are skipped, so a stopped run resumes; CALIBRATE=0
# builds the banks only (raw scores, for runs with `--raw-scores`). LEVEL=1 INPLANE=36
# builds finer banks (5,112 templates, about 20 x the build time; docs/results.md
# "Session 24" compares them).
#
# `run` runs the rows (`dcspose estimate --boxes detect --refine icp --top-k 20 --threads
# 2 --no-spin`, `--background reference` for the taught tray, `--boxes gt --verify` for
# the boxes, the real frames also through the daemon's example config; `dcspose eval`)
# into WORK/rows/TAG_NAME_*, each row whose set exists; extra options go to every
# estimate (e.g. a flag under test). REALCFG names another daemon config for the real
# frames' second row (an older binary refuses the example's newer keys). `table` prints
# the summary of one or more TAGs (scripts/clutter_table.py). Nothing here is tuned on the sets it makes.
# Needs a release build (cargo build --release -p dcspose-tools) and scripts/setup.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
bin=${DCSPOSE_BIN:-target/release/dcspose}
data=$(shared_data_dir) || { echo "eval_clutter: no shared data (DCSPOSE_DATA)" >&2; exit 1; }
P=$data/parts
TEST=$P/1002_tray_bottom.STL,$P/ADIS16480.STL,$P/cycloidal.ply,$P/featuretype.STL,$P/idler_riser.STL,$P/octagonal_pocket.stl,$P/plate_holes.STL,$P/round.stl,$P/soup.stl,$P/torus.STL
OTHER=$P/angle_block.STL,$P/box.STL,$P/counter.unitsmm.STL,$P/cylinder.stl,$P/fixed_top.ply,$P/multibody.stl
L=$data/tless/models_stl
TLESS=$L/obj_02.stl,$L/obj_08.stl,$L/obj_11.stl,$L/obj_19.stl,$L/obj_23.stl,$L/obj_26.stl

synth() { # out layout seed scenes images meshes [extra...]
  local out=$1 layout=$2 seed=$3 scenes=$4 images=$5 meshes=$6
  shift 6
  [ -d "$out/test" ] && return 0
  "$bin" synth --meshes "$meshes" --layout "$layout" --seed "$seed" --scenes "$scenes" \
    --images-per-scene "$images" --out "$out" "$@" >/dev/null
}

real_set() { # out: the five real frames as one BOP scene (cam_K 525/525/319.5/239.5, depth in mm)
  local out=$1 s=$1/test/000001 i
  [ -d "$s" ] && return 0
  mkdir -p "$s/rgb" "$s/depth"
  for i in 0 1 2 3 4; do
    cp "$data/rgbd_real/color/0000$i.jpg" "$s/rgb/00000$i.jpg"
    cp "$data/rgbd_real/depth/0000$i.png" "$s/depth/00000$i.png"
  done
  {
    echo "{"
    for i in 0 1 2 3 4; do
      sep=,
      [ $i = 4 ] && sep=
      echo "  \"$i\": {\"cam_K\": [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0], \"depth_scale\": 1.0}$sep"
    done
    echo "}"
  } >"$s/scene_camera.json"
  echo "{\"0\": [], \"1\": [], \"2\": [], \"3\": [], \"4\": []}" >"$s/scene_gt.json"
  cp "$s/scene_gt.json" "$s/scene_gt_info.json"
}

cmd=${1:?usage: scripts/eval_clutter.sh sets|banks|run|table WORK ...}
work=${2:?WORK}
mkdir -p "$work"
case $cmd in
sets)
  name=${3:?NAME} base=${4:?BASE}
  synth "$work/${name}_tabletop" tabletop "${base}1" 10 2 "$TEST"
  synth "$work/${name}_pile" pile "${base}2" 6 2 "$TEST" --empty-depth
  synth "$work/${name}_empty" empty "${base}3" 10 1 "$TEST" --empty-depth
  synth "$work/${name}_other" tabletop "${base}4" 10 1 "$OTHER" --first-obj-id 101
  synth "$work/${name}_tless" tabletop "${base}5" 10 1 "$TLESS" --first-obj-id 301
  real_set "$work/real"
  echo "sets: $work/${name}_{tabletop,pile,empty,other,tless} and $work/real"
  ;;
dev)
  synth "$work/dev_tabletop" tabletop 721 6 2 "$OTHER" --first-obj-id 101
  synth "$work/dev_pile" pile 762 4 2 "$OTHER" --first-obj-id 101 --empty-depth
  echo "sets: $work/dev_{tabletop,pile}"
  ;;
banks)
  banks=${3:?BANKS} name=${4:?NAME}
  models=$work/${name}_tabletop/models
  [ -d "$models" ] || { echo "eval_clutter: no $models (run \`sets\` or \`dev\` first)" >&2; exit 1; }
  mkdir -p "$banks"
  for m in "$models"/obj_*.ply; do
    n=$(basename "$m" .ply)
    n=$((10#${n#obj_}))
    b=$(printf '%s/obj_%06d.bank' "$banks" "$n")
    if [ ! -f "$b" ]; then
      "$bin" bank build --mesh "$m" --obj-id "$n" --out "$b.part" --level "${LEVEL:-0}" --inplane "${INPLANE:-12}" \
        --threads 2 --quiet
      mv "$b.part" "$b"
    fi
    [ "${CALIBRATE:-1}" = 0 ] || [ -f "${b%.bank}.accept.toml" ] && continue
    "$bin" calibrate accept --bank "$b" --mesh "$m" --negatives "$data/random_shapes" \
      >"${b%.bank}.calibrate.log" 2>&1
    tail -n 1 "${b%.bank}.calibrate.log"
  done
  ;;
run)
  banks=${3:?BANKS} name=${4:?NAME} tag=${5:?TAG}
  shift 5
  rows=$work/rows
  mkdir -p "$rows"
  row() { # set-suffix row-suffix eval(0/1) options...
    local set=$1 r=$rows/${tag}_${name}_$2 ev=$3
    shift 3
    local ds=$work/${name}_$set
    [ "$set" = real ] && ds=$work/real
    [ -d "$ds/test" ] || return 0
    [ -f "$r.csv" ] && return 0
    "$bin" estimate --dataset "$ds" --banks "$banks" --models "$work/${name}_tabletop/models" --out "$r.csv.part" \
      --threads 2 --no-spin --refine icp --top-k 20 "$@" >"$r.log" 2>&1
    mv "$r.csv.part" "$r.csv"
    if [ "$ev" = 1 ]; then
      "$bin" eval --dataset "$ds" --results "$r.csv" --json "$r.json" >>"$r.log" 2>&1
    fi
  }
  row tabletop tabletop 1 --boxes detect "$@"
  row pile pile 1 --boxes detect "$@"
  row pile tray 1 --boxes detect --background reference "$@"
  row empty empty 0 --boxes detect "$@"
  row empty emptytray 0 --boxes detect --background reference "$@"
  row other other 0 --boxes detect "$@"
  row tless tless 0 --boxes detect "$@"
  row real real 0 --boxes detect "$@"
  row real realcfg 0 --boxes detect --config "${REALCFG:-config/dcsposed.example.toml}" "$@"
  row tabletop gt_tabletop 1 --boxes gt --verify "$@"
  row pile gt_pile 1 --boxes gt --verify "$@"
  echo "rows: $rows/${tag}_${name}_*"
  ;;
table)
  name=${3:?NAME}
  shift 3
  .venv/bin/python scripts/clutter_table.py --rows "$work/rows" --set "$name" "$@"
  ;;
*)
  echo "eval_clutter: unknown command $cmd (sets, banks, run, table)" >&2
  exit 2
  ;;
esac
