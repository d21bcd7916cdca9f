# Where can the paper's two arms carry 5 kg, and 50 kg, in a 2 s move? A coarse grid of goals
# (2 cm), refined near each method's feasibility boundary and its 5 and 50 kg iso-capacity lines:
# 4 rounds find them to 1.25 mm, as a 129 x 129 grid (16 641 tasks) would, from 3 833 tasks.
# `coop-dynamics study config/studies/paper_refine.yaml --out refine_study/`
name: paper refined
config: ../paper.yaml
motion: quintic
goals:
  grid:
    dx: {from: -0.08, to: 0.08, num: 9}
    dy: {from: -0.08, to: 0.08, num: 9}
durations: [2.0]
dt: 0.02
payloads: [object]
methods: [zero_internal, optimal]
weights: {equal: null}
levels: [5, 50]            # iso-capacity lines on the maps (kg), refined below
refine: {rounds: 4, max_tasks: 8000}
