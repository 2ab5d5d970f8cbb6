# Separate: push the {avoid} blocks away from the {center} block by pushing the centre block.
# "each: avoid" asks the question once per avoid block and splits its weight equally among them.
world: langtable
slots: [center, avoid]
subgoals:
  - name: separate the {center}
    done_threshold: 0.9
    questions:
      - family: peg_touching_block
        slots: {target: center}
        answer: yes
        weight: 0.6
      - family: block_touching_block
        slots: {a: avoid, b: center}
        each: avoid
        answer: no
        weight: 0.4
        done: true
