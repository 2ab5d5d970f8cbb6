# LangTable question paraphrases. The first template of each family is its canonical wording (the
# one the planner's task specs ask). polarity: positive -> the answer is the family's predicate;
# negative -> the answer is its negation (e.g. "did it stay still?" for "block moved").
# Slots: {a} {b} {target} (objects, read as e.g. "red moon"), {direction}, {region}.
world: langtable
families:
  block_touching_block:
    - {text: "Is the {a} touching the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} touching?", polarity: positive}
    - {text: "Is the {a} in contact with the {b}?", polarity: positive}
    - {text: "Does the {a} touch the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} touching each other?", polarity: positive}
    - {text: "Is the {a} right next to the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} in contact?", polarity: positive}
    - {text: "Is the {a} pressed against the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} apart?", polarity: negative}
    - {text: "Is the {a} separated from the {b}?", polarity: negative}
  peg_touching_block:
    - {text: "Is the robotic peg touching the {target}?", polarity: positive}
    - {text: "Is the robot touching the {target}?", polarity: positive}
    - {text: "Is the peg in contact with the {target}?", polarity: positive}
    - {text: "Does the robotic peg touch the {target}?", polarity: positive}
    - {text: "Is the robot's peg right next to the {target}?", polarity: positive}
    - {text: "Is the robotic peg in contact with the {target}?", polarity: positive}
    - {text: "Is the robot arm touching the {target}?", polarity: positive}
    - {text: "Is the peg touching the {target}?", polarity: positive}
    - {text: "Is the robotic peg away from the {target}?", polarity: negative}
  block_in_region:
    - {text: "Is the {a} in the {region} of the board?", polarity: positive}
    - {text: "Is the {a} located in the {region} of the board?", polarity: positive}
    - {text: "Is the {a} at the {region} of the table?", polarity: positive}
    - {text: "Does the {a} sit in the {region} of the board?", polarity: positive}
    - {text: "Can the {a} be found in the {region} of the board?", polarity: positive}
    - {text: "Is the {a} placed in the {region} of the board?", polarity: positive}
    - {text: "Is the {a} outside the {region} of the board?", polarity: negative}
  peg_direction_of_block:
    - {text: "Is the robotic peg {direction} the {target}?", polarity: positive}
    - {text: "Is the peg {direction} the {target}?", polarity: positive}
    - {text: "Is the robot {direction} the {target}?", polarity: positive}
    - {text: "Is the robotic peg positioned {direction} the {target}?", polarity: positive}
    - {text: "Does the robotic peg sit {direction} the {target}?", polarity: positive}
    - {text: "Is the robot's peg located {direction} the {target}?", polarity: positive}
  block_direction_of_block:
    - {text: "Is the {a} {direction} the {b}?", polarity: positive}
    - {text: "Is the {a} located {direction} the {b}?", polarity: positive}
    - {text: "Is the {a} positioned {direction} the {b}?", polarity: positive}
    - {text: "Does the {a} sit {direction} the {b}?", polarity: positive}
    - {text: "Looking at the board, is the {a} {direction} the {b}?", polarity: positive}
    - {text: "Is the {a} placed {direction} the {b}?", polarity: positive}
  block_moved_direction:
    - {text: "Did the {a} move {direction}?", polarity: positive}
    - {text: "Was the {a} pushed {direction}?", polarity: positive}
    - {text: "Has the {a} moved {direction}?", polarity: positive}
    - {text: "Did the {a} get pushed {direction}?", polarity: positive}
    - {text: "Did the {a} shift {direction}?", polarity: positive}
    - {text: "Has the {a} been moved {direction}?", polarity: positive}
  block_moved:
    - {text: "Did the {a} move?", polarity: positive}
    - {text: "Has the {a} moved?", polarity: positive}
    - {text: "Was the {a} pushed?", polarity: positive}
    - {text: "Did the {a} change position?", polarity: positive}
    - {text: "Has the {a} been displaced?", polarity: positive}
    - {text: "Did the {a} stay still?", polarity: negative}
    - {text: "Is the {a} still in the same place?", polarity: negative}
    - {text: "Did the {a} remain where it was?", polarity: negative}
  peg_moved_direction:
    - {text: "Did the robotic peg move {direction}?", polarity: positive}
    - {text: "Has the robot moved {direction}?", polarity: positive}
    - {text: "Did the robot's peg go {direction}?", polarity: positive}
    - {text: "Did the peg travel {direction}?", polarity: positive}
    - {text: "Has the robotic peg moved {direction}?", polarity: positive}
    - {text: "Did the robot arm move {direction}?", polarity: positive}
  blocks_closer:
    - {text: "Are the {a} and the {b} closer together?", polarity: positive}
    - {text: "Did the {a} get closer to the {b}?", polarity: positive}
    - {text: "Has the distance between the {a} and the {b} decreased?", polarity: positive}
    - {text: "Are the {a} and the {b} nearer to each other now?", polarity: positive}
    - {text: "Did the {a} and the {b} move closer together?", polarity: positive}
    - {text: "Is the {a} closer to the {b} than before?", polarity: positive}
    - {text: "Did the {a} and the {b} fail to get closer together?", polarity: negative}
  peg_closer_to_block:
    - {text: "Is the robotic peg closer to the {target}?", polarity: positive}
    - {text: "Did the robot get closer to the {target}?", polarity: positive}
    - {text: "Has the robotic peg moved closer to the {target}?", polarity: positive}
    - {text: "Is the peg nearer to the {target} than before?", polarity: positive}
    - {text: "Did the robotic peg approach the {target}?", polarity: positive}
    - {text: "Has the distance between the robotic peg and the {target} decreased?", polarity: positive}
    - {text: "Did the robotic peg fail to get closer to the {target}?", polarity: negative}
