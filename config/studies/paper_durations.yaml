# The paper's example (config/paper.yaml): its forward run under the constant torques of Table 1,
# from rest, cut at every run length from 0.5 s to 3 s; the DLCC of both of the paper's methods,
# the zero-internal one with both right inverses of W (eq. 8's equal split and the Moore-Penrose
# inverse). `coop-dynamics study config/studies/paper_durations.yaml --out paper_study/`
name: paper
config: ../paper.yaml
motion: forward          # the config's constant torques from rest, for each duration (goals unused)
durations: {from: 0.5, to: 3.0, num: 26}
dt: 0.001
payloads: [object]
methods: [zero_internal, optimal]
zero_internal_splits: [equal, pseudo_inverse]
weights: {equal: null}
references:
  "paper, zero internal: 24.21 kg": 24.21
  "paper, optimal: 98.81 kg": 98.81
