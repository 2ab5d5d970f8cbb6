# Stacking, two subgoals: grasp the {a} cube, then put it on top of the {b} cube.
world: ogbench
slots: [a, b]
subgoals:
  - name: grasp the {a}
    done_threshold: 0.9
    questions:
      - family: cube_grasped
        slots: {a: a}
        answer: yes
        weight: 1.0
        done: true
  - name: put the {a} on the {b}
    done_threshold: 0.9
    # The paper's sum of W p, not the log: placing trades "grasped" against "on top", and the log
    # ranked placing candidates at corr 0.09 with the true progress against 0.80 for the sum
    # (benchmarks/value_ranking.py --world ogbench, docs/planning.md).
    objective: prob
    questions:
      - family: cube_on_cube
        slots: {a: a, b: b}
        answer: yes
        weight: 0.6
        done: true
      - family: cube_grasped
        slots: {a: a}
        answer: yes
        weight: 0.4
