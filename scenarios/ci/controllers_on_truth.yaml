# Each registered controller, fed the truth: it must follow the serpentine within 5 cm on
# average, never stray 25 cm, and finish without touching a tree or post.
name: controllers_on_truth
sweep: ../sweeps/controllers_on_truth.yaml
criteria:
  - {metric: tracking_lateral_mean, op: "<", bound: 0.05, over: mean}
  - {metric: tracking_lateral_max, op: "<", bound: 0.25, over: each}
  - {metric: completion, op: ">=", bound: 0.999, over: each}
  - {metric: collisions, op: "==", bound: 0, over: max}
