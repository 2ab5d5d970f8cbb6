# Block to block: push the {a} block until it touches the {b} block. A multi-step task
# (push_A_to_B_then_C_to_D) is this subgoal once per push, in order.
world: langtable
slots: [a, b]
subgoals:
  - name: push the {a} to the {b}
    done_threshold: 0.9
    questions:
      - family: block_touching_block
        slots: {a: a, b: b}
        answer: yes
        weight: 0.8
        done: true
      - family: blocks_closer
        slots: {a: a, b: b}
        answer: yes
        weight: 0.2
