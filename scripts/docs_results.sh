#!/usr/bin/env bash
# Regenerates the results committed under docs/results/ (tables, figures, reports).
#
# Runs that are already finished under results/ are read from their checkpoints, not
# recomputed; on a fresh clone this runs everything, about 5 hours on 2 cores
# (see docs/reproduction.md for the time per seed). Use: scripts/docs_results.sh [SEEDS...]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
SEEDS=${*:-0 1 2}
# The experiments beyond the paper and the sigma_2 variants run at a reduced size (6 DAgger
# epochs of 25 episodes, 50 training passes from scratch), as docs/beyond.md and
# docs/reproduction.md say; LITERAL is the paper's training read literally (100 passes over the
# data, retrained from scratch), which the paper's presets replaced by 100 warm-started updates.
LITERAL=(--set novice.train_steps= --set novice.warm_start=false)
SMALL=(--set dagger.epochs=6 --set dagger.episodes=25 --set dagger.eval_episodes=25 "${LITERAL[@]}"
       --set novice.train_epochs=50)

collect() {  # collect NAME OUT ARGS...: run (or read) a reproduction, copy its table, figures and report
  local name=$1 out=$2; shift 2
  "$BIN/dropdagger" reproduce "$@" --seeds $SEEDS --out "$out" --workers 2 --quiet
  mkdir -p "docs/results/$name"
  cp "$out/results.csv" "$out/reproduce.json" "docs/results/$name/"
  cp "$out"/figures/*.png "docs/results/$name/"
  "$BIN/dropdagger" report "$out" > "docs/results/$name/report.md"
}

collect paper results/paper all
"$BIN/dropdagger" report results/paper --claims > docs/results/paper/claims.md
"$BIN/dropdagger" report results/paper --per-seed > docs/results/paper/per_seed.md
"$BIN/dropdagger" plot results/paper --fans --out docs/results/paper
"$BIN/python" scripts/tau_ball.py results/paper/runs/half_cheetah-run*/dropout_dagger_*/seed* \
  results/paper/runs/dubins_room-exit/dropout_dagger_*p0.6_tau0.3_d0.05*/seed* > docs/results/paper/tau_ball.md
collect literal results/literal all --set task_kwargs.sigma_2=10.0 "${LITERAL[@]}"
collect beyond_cheetah results/beyond_cheetah concrete_cheetah concrete_cheetah_noisy "${SMALL[@]}"
collect beyond_dubins results/beyond concrete_dubins discrete_dubins discrete_dubins_tau1 \
  --set task_kwargs.sigma_2=1.0 "${SMALL[@]}"
# gym's HalfCheetah-v1 conventions with 5 passes from scratch: the study's H16 at full size.
collect gym5 results/gym5 fig3 fig4 --set 'task_kwargs.convention="gym"' "${LITERAL[@]}" --set novice.train_epochs=5
"$BIN/dropdagger" report results/gym5 --claims > docs/results/gym5/claims.md
"$BIN/python" scripts/tau_ball.py results/gym5/runs/half_cheetah-run*/dropout_dagger_*/seed* > docs/results/gym5/tau_ball.md
collect sigma2_1 results/sigma2_1 fig5 --set task_kwargs.sigma_2=1.0 "${SMALL[@]}"
collect sigma2_1_full results/sigma2_1_full fig5 --set task_kwargs.sigma_2=1.0 "${LITERAL[@]}"
collect sigma2_0.1 results/sigma2_0.1 fig5 --set task_kwargs.sigma_2=0.1 "${SMALL[@]}"
# Single seeds (20 each) against the published runs, and the trade-off's tables; their seeds are
# fixed, whatever SEEDS says.
many() {  # many NAME OUT FIRST LAST PRESETS...: seeds FIRST..LAST of presets, copied with their per-seed pages
  local name=$1 out=$2 first=$3 last=$4; shift 4
  "$BIN/dropdagger" reproduce "$@" --seeds $(seq "$first" "$last") --out "$out" --workers 2 --quiet
  mkdir -p "docs/results/$name"
  cp "$out/results.csv" "$out/reproduce.json" "docs/results/$name/"
  cp "$out"/figures/*.png "docs/results/$name/"
  "$BIN/dropdagger" report "$out" --per-seed > "docs/results/$name/per_seed.md"
  "$BIN/dropdagger" report "$out" --per-seed --claims > "docs/results/$name/claims_per_seed.md"
  "$BIN/dropdagger" plot "$out" --fans --out "docs/results/$name"
  "$BIN/dropdagger" report "$out" --tradeoff > "docs/results/$name/tradeoff.md"
}
many fig5_seeds20 results/fig5_seeds20 0 19 fig5
many fig3_seeds20 results/fig3_seeds20 0 19 fig3
many fig4_seeds20 results/fig4_seeds20 0 19 fig4
many fig6_seeds20 results/fig6_seeds20 0 19 fig6
many tradeoff_dubins results/tradeoff_dubins 0 19 tradeoff_dubins
many tradeoff_cheetah results/tradeoff_cheetah 0 19 tradeoff_cheetah
many tradeoff_cheetah_grid results/tradeoff_cheetah_grid 0 2 tradeoff_cheetah_grid
many tradeoff_dubins_grid results/tradeoff_dubins_grid 0 2 tradeoff_dubins_grid
many tradeoff_fig5_grid results/tradeoff_fig5_grid 0 2 tradeoff_fig5_grid
many tradeoff_cheetah_hidden_grid results/tradeoff_cheetah_hidden_grid 0 2 tradeoff_cheetah_hidden_grid
many tradeoff_cheetah_hidden results/tradeoff_cheetah_hidden 0 9 tradeoff_cheetah_hidden
# Every gate on three tasks (docs/gates.md), 20 seeds at full size: its report, the burden
# figures and which gate wins where.
"$BIN/dropdagger" reproduce gates --seeds $(seq 0 19) --out results/gates --workers 2 --quiet
mkdir -p docs/results/gates
cp results/gates/results.csv results/gates/reproduce.json docs/results/gates/
"$BIN/dropdagger" plot results/gates --out docs/results/gates
"$BIN/dropdagger" plot results/gates --burden --out docs/results/gates
"$BIN/dropdagger" report results/gates > docs/results/gates/report.md
"$BIN/python" scripts/gates_verdicts.py results/gates > docs/results/gates/verdicts.md
