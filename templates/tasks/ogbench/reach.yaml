# Reach: bring the gripper to the {target} cube (the paper's OGBench reach spec).
world: ogbench
slots: [target]
subgoals:
  - name: reach the {target}
    done_threshold: 0.9
    questions:
      - family: gripper_touching_cube
        slots: {target: target}
        answer: yes
        weight: 0.8
        done: true
      - family: gripper_closer_to_cube
        slots: {target: target}
        answer: yes
        weight: 0.2
