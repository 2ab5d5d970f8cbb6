# Reach: bring the peg to the {target} block (the paper's reach spec).
world: langtable
slots: [target]
subgoals:
  - name: reach the {target}
    done_threshold: 0.9
    questions:
      - family: peg_touching_block
        slots: {target: target}
        answer: yes
        weight: 0.8
        done: true
      - family: peg_closer_to_block
        slots: {target: target}
        answer: yes
        weight: 0.2
