#!/usr/bin/env bash
# The converged atlas (analysis/atlas/README.md), from a fresh clone after `make setup`, run from
# the repository root or anywhere else:
#
#     bash analysis/atlas/make_atlas.sh                     # every step, in order
#     STEPS="grid products" bash analysis/atlas/make_atlas.sh
#
# Every step resumes: runs are found by their run ids, so a finished run is skipped and an
# interrupted one resumes from its checkpoint; after a kill (or the end of a session) run the
# same command again. A step still running on the workspace is not started twice (exit 3).
# Workspace: runs/atlas ($PYEXP_WORKSPACE overrides it); products are written to
# analysis/atlas/. The workspace does not outlive its machine: each run's record is written
# into analysis/atlas/records/ as it finishes (steps earlystop, grid, full; again by
# products), and step restore, the first, puts them into a new workspace, so a fresh clone
# computes only what is not recorded. Commit records/ often: a lost machine loses the runs
# finished since its last commit, and every unfinished run (no checkpoint is recorded).
#
# Steps, and their compute on 2 cores (measured on the first machine, an Intel Xeon with
# AVX-512, to 2026-12-17; the machine since then, an AMD EPYC without it, takes ~1.3-1.6 times
# as long; README.md has the wall times):
#   restore    the finished runs of records/ into the workspace where it lacks them (seconds;
#              they have no snapshots or checkpoints)
#   earlystop  six grid points spanning the classes at 2000 particles (they are grid runs too):
#              ~5 min each on one thread; `early_stop_study.py` replays stop criteria on them
#   grid       `pyexp atlas run`: all 135 points at 2000 and 4000 particles, then refinement at
#              8000 and 16000 of every point whose class moved or lies near a threshold of
#              Table 1 (pyexp.atlas). Measured on one thread of this machine shared with
#              another run: 2000, 2-7 min a run (median 3), 7.8 h for the 135; 4000, 6-8 min
#              a run, ~15 h for the 135; 8000 and 16 000, estimated from those by N^(4/3)
#              (`pyexp atlas status`): ~16 and ~40 min a run. No refinement
#              run starts once the refinement runs have recorded BUDGET_HOURS of wall time in
#              all, finished or not (over every call: it survives kills and sessions), and a
#              round starts only the new runs the rest pays for at their estimated cost.
#              `pyexp atlas status` prints what is still to run and its cost from the runs done.
#   full       the 200 m/s, 15 deg collision with 1e5 particles to 1e5 s, late phase,
#              snapshots at the times of the study's Fig. 2, and the time step over the
#              particles with neighbours (numerics.cfl_particles=interacting: with the paper's
#              rule, one escaped particle at its frozen density of 45 kg/m^3 held dt at 0.09 s
#              from 9.3e3 s on; docs/performance.md). Measured: ~5 steps/s on one shared
#              thread at dt ~ 0.24 s: ~24 h on one thread (FULL_THREADS=1 beside one grid
#              worker, as it was run), less on two
#   products   tables and figures from the catalogue (minutes)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
PY="${PY:-$root/.venv/bin/python}"
WS="${PYEXP_WORKSPACE:-$root/runs/atlas}"
STEPS="${STEPS:-restore earlystop grid full products}"
BUDGET_HOURS="${BUDGET_HOURS:-48}"
WORKERS="${WORKERS:-2}"
FULL_THREADS="${FULL_THREADS:-2}"   # threads of the 1e5-particle run (1 when it shares the machine with a grid worker)
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
pyexp() { "$PY" -m pyexp "$@"; }

# Every run: equal-mass bodies (the default), to 1e5 s as in the study, with the late-phase
# softer material once fragmentation has ended (validated: `pyexp verify --only late_phase`).
# The early stop does NOT stop these runs. On the six points of step earlystop the default
# criterion missed M_lr at 1e5 s by up to 15 % (4.6 % where a fragment returns at 8.7e4 s), and the
# one criterion that kept all six within 0.5 % and 0.01 (0.1 %, 0.005 over 20 t_acc, from 30
# t_acc on) would have saved 18 % of the simulated time (before-reset/early_stop.csv, the lost
# workspace's; README.md). It is
# enabled only to measure the outcome at each of its checks (every t_acc from contact), and
# its earliest stop, 1e4 t_acc (1.6e7 s), lies beyond t_end: so every run records its M_lr,
# b/a, c/a and class at every t_acc to 1e5 s, and any stop criterion can be replayed on it.
SCHEME=(--t-end 1e5 --set late_phase.enabled=true
        --set early_stop.enabled=true --set early_stop.min_time_t_acc=10000)
RESUME=(--allow-code-change)        # a run interrupted under one commit resumes under the next
LADDER="${LADDER:-2000,4000,8000,16000}"
# DEADLINE_HOURS (e.g. the time left before the machine goes) counts from this script's start
if [ -n "${DEADLINE_HOURS:-}" ]; then
  [[ $DEADLINE_HOURS =~ ^[0-9]*[.]?[0-9]+$ ]] || {
    echo "make_atlas.sh: DEADLINE_HOURS=$DEADLINE_HOURS must be a number of hours" >&2; exit 2; }
  deadline_at=$(awk -v h="$DEADLINE_HOURS" -v now="$(date +%s)" 'BEGIN { printf "%d", now + h * 3600 }')
fi
hours_left() {
  awk -v at="$deadline_at" -v now="$(date +%s)" 'BEGIN { x = (at - now) / 3600; printf "%.4f", (x > 0.0001 ? x : 0.0001) }'
}

for step in $STEPS; do
  echo "== $step ($(date -u +%FT%TZ))"
  # one instance of a step per workspace: a second `grid` would find the first one's runs
  # locked, count them as failed and start the runs after them, on the cores the first uses.
  # The lock is held by this shell and the pyexp processes it starts (they inherit the file
  # descriptor), and the system drops it when they end, however they end. The sweep's worker
  # processes do not inherit it: a worker whose client was killed keeps its run for up to
  # sweep.ORPHAN_GRACE_S while it checkpoints, and a restart within that time counts that
  # run as failed once (the next call runs it). Without flock (util-linux) there is no lock.
  if command -v flock > /dev/null; then
    mkdir -p "$WS"
    lock="$WS/.make_atlas-$step.lock"
    exec 9> "$lock"
    flock -n 9 || { echo "make_atlas.sh: step $step is already running on $WS: a process" \
      "holds $lock (\`fuser -v $lock\` names it); let it finish, or stop it first" >&2; exit 3; }
  fi
  case $step in
    restore)
      # any failure stops here: a refused record (named) is a damaged committed file, and a
      # full disk would otherwise have the grid compute again every run it holds. It runs
      # under its own lock, not grid's: a grid running meanwhile finds a restored run done,
      # and a restore finds a run the grid has begun already there (and keeps it)
      if [ -d "$here/records" ]; then
        pyexp catalog restore "$here/records" --workspace "$WS"
      fi ;;
    earlystop)
      for p in 50:30 100:5 200:5 200:15 300:40 375:15; do
        pyexp run --v-imp "${p%%:*}" --theta "${p##*:}" --n 2000 "${SCHEME[@]}" \
          --workspace "$WS" --threads 1 --quiet "${RESUME[@]}"
      done
      pyexp catalog archive "$here/records" --workspace "$WS"
      "$PY" "$here/early_stop_study.py" --workspace "$WS" --csv "$here/early_stop.csv" ;;
    grid)
      # exit 1: some runs failed (named above; their points say so, the tables are written);
      # the later steps go on, and this script exits 1 at the end. Anything else stops it.
      # --records: each run's record is written into records/ as the run finishes (commit it:
      # a workspace lost with its machine then loses only the runs in flight)
      # with DEADLINE_HOURS: start no run that would not end by then, at 1.5 times its cost
      # estimated from the finished runs; the rest wait for a later call
      deadline=()
      if [ -n "${deadline_at:-}" ]; then deadline=(--deadline-hours "$(hours_left)"); fi
      pyexp atlas run "${SCHEME[@]}" --ladder "$LADDER" --budget-hours "$BUDGET_HOURS" \
        --workers "$WORKERS" --threads-per-run 1 --workspace "$WS" --quiet "${RESUME[@]}" \
        --records "$here/records" "${deadline[@]}" \
        --csv "$here/atlas.csv" || { rc=$?; [ "$rc" -eq 1 ] || exit "$rc"; failed_runs=1; } ;;
    full)
      if [ -n "${deadline_at:-}" ]; then
        echo "make_atlas.sh: step full skipped: the 1e5-particle run takes ~24 h of one thread," \
          "past DEADLINE_HOURS=$DEADLINE_HOURS"
        continue
      fi
      pyexp run --v-imp 200 --theta 15 --n 100000 "${SCHEME[@]}" \
        --set output.snapshot_times=[0,2000,6000,20000,30000,50000] \
        --set numerics.cfl_particles=interacting \
        --workspace "$WS" --threads "$FULL_THREADS" --quiet "${RESUME[@]}"
      pyexp catalog archive "$here/records" --workspace "$WS"
      # the study's Fig. 2: the particles on the orbital plane at those times (and at 1e5 s),
      # on one scale, +-300 km about the centre of mass (the bodies start 200 km apart; the
      # elongated remnant is ~300 km long; escaping debris leaves the frame), coloured by the
      # body they started in (the damage is 1 everywhere after contact and says nothing)
      rid=$(pyexp catalog --workspace "$WS" query \
            "SELECT run_id FROM runs WHERE n_requested = 100000 AND v_imp = 200 AND theta_imp = 15
             ORDER BY created_at" \
            | tail -n 1 | tr -d ' ')
      # (a run restored from its record has no snapshots: the figure committed is kept)
      if ls "$WS/$rid/snapshots/"snap_*.hdf5 > /dev/null 2>&1; then
        pyexp plot sequence --workspace "$WS" --run "$rid" --color body --axis z --extent 300 \
          --out "$here/fig2_200_15_n100000.png"
      else
        echo "make_atlas.sh: run $rid has no snapshots in $WS (restored from its record):" \
          "fig2_200_15_n100000.png is not redrawn"
      fi ;;
    products)
      pyexp atlas status "${SCHEME[@]}" --ladder "$LADDER" --budget-hours "$BUDGET_HOURS" \
        --workspace "$WS" --csv "$here/atlas.csv" --markdown "$here/atlas.md" --figures "$here"
      # the records of the finished runs, so that they outlive this workspace (step restore):
      # after the table, so that every run it gives has its record (tests/test_atlas_records.py)
      pyexp catalog archive "$here/records" --workspace "$WS"
      # every resolution of 200 m/s, 15 deg (the ladder's and the 1e5-particle run), once one
      # has finished (before, the figure of another workspace would be left standing)
      where="v_imp = 200 AND theta_imp = 15 AND t_end = 100000"
      finished=$(pyexp catalog --workspace "$WS" query \
                 "SELECT count(*) AS n FROM runs WHERE $where AND status = 'done'" | tail -n 1 | tr -d ' ')
      if [ "$finished" -gt 0 ]; then
        pyexp plot resolution --workspace "$WS" --out "$here/resolution_200_15.png" --where "$where"
      else
        rm -f "$here/resolution_200_15.png"
        echo "make_atlas.sh: no run of 200 m/s, 15 deg has finished: resolution_200_15.png not drawn"
      fi
      # ... and as a table: each run's outcome at its last measured time beside its cost
      pyexp catalog --workspace "$WS" query "SELECT r.n_particles, o.shape_class,
        round(o.m_lr_ratio, 3) AS m_lr, round(o.b_a, 3) AS b_a, round(o.c_a, 3) AS c_a,
        round(o.t) AS t_outcome, r.steps, round(r.wall_seconds) AS wall_s, r.threads, r.status,
        r.run_id FROM runs r LEFT JOIN outcomes o ON o.run_id = r.run_id
        AND o.t = (SELECT max(t) FROM outcomes WHERE run_id = r.run_id)
        WHERE r.v_imp = 200 AND r.theta_imp = 15 ORDER BY r.n_particles" \
        > "$here/resolution_200_15.txt"
      pyexp catalog --workspace "$WS" export "$here/runs.csv"
      "$PY" "$here/early_stop_study.py" --workspace "$WS" --csv "$here/early_stop.csv"
      "$PY" "$here/changes.py" --workspace "$WS" --atlas "$here/atlas.csv" \
        --first "$here/first-atlas-2000/atlas.csv" --csv "$here/changes.csv"
      # (each summary is written under a temporary name and renamed once its script has
      # succeeded: a failing one stops this script and leaves the committed file as it was)
      "$PY" "$root/analysis/conservation_report.py" --workspace "$WS" \
        --csv "$here/conservation.csv" > "$here/conservation.tmp.txt"
      mv "$here/conservation.tmp.txt" "$here/conservation.txt"; cat "$here/conservation.txt"
      # the runs computed again against those of the workspace lost on 2026-12-17 (before-reset/)
      "$PY" "$here/reproduction.py" --workspace "$WS" --before "$here/before-reset/runs.csv" \
        --csv "$here/reproduction.csv" > "$here/reproduction.tmp.txt"
      mv "$here/reproduction.tmp.txt" "$here/reproduction.txt"; cat "$here/reproduction.txt"
      # README.md's generated sections: progress, wall times, classes, changes, every point
      "$PY" "$here/readme_tables.py" --workspace "$WS" --ladder "$LADDER" \
        --budget-hours "$BUDGET_HOURS" ;;
    *) echo "unknown step $step" >&2; exit 2 ;;
  esac
done
if [ -n "${failed_runs:-}" ]; then
  echo "make_atlas.sh: some grid runs failed (above, and in atlas.csv's reasons); run again to retry" >&2
  exit 1
fi
