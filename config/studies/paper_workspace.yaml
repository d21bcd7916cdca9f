# Where in the plane can the paper's two arms carry their bar, and how fast? Quintic moves of the
# object's centre from the configured start pose to a grid of goals (a displacement in x and y),
# for three move durations; both of the paper's methods and the best achievable capacity.
# (The paper's 0.55 N m motors and 7.5 kg links allow only short, slow moves: a 10 cm move in
# 0.5 s is out of reach for any payload.)
# `coop-dynamics study config/studies/paper_workspace.yaml --out ws_study/`
name: paper workspace
config: ../paper.yaml
motion: quintic
goals:
  grid:
    dx: {from: -0.04, to: 0.04, num: 5}
    dy: {from: -0.04, to: 0.04, num: 5}
durations: [1.0, 2.0, 3.0]
dt: 0.02
payloads: [object]
methods: [zero_internal, optimal, best]
weights: {equal: null}
levels: [10, 50]           # iso-capacity lines on the maps (kg)
