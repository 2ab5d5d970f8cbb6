# OGBench cube question paraphrases. The first template of each family is its canonical wording
# (the one the planner's task specs ask). polarity: positive -> the answer is the family's
# predicate; negative -> its negation. Slots: {a} {b} {target} (objects, read as e.g. "red cube").
world: ogbench
families:
  cube_grasped:
    - {text: "Is the robot grasping the {a}?", polarity: positive}
    - {text: "Is the robotic gripper holding the {a}?", polarity: positive}
    - {text: "Is the {a} in the robot's grip?", polarity: positive}
    - {text: "Is the gripper grasping the {a}?", polarity: positive}
    - {text: "Does the robot have the {a} in its gripper?", polarity: positive}
    - {text: "Is the robot holding the {a}?", polarity: positive}
    - {text: "Is the {a} free of the robot's grip?", polarity: negative}
  gripper_touching_cube:
    - {text: "Is the robotic gripper touching the {target}?", polarity: positive}
    - {text: "Is the robot touching the {target}?", polarity: positive}
    - {text: "Is the gripper in contact with the {target}?", polarity: positive}
    - {text: "Does the robotic gripper touch the {target}?", polarity: positive}
    - {text: "Is the robot's gripper touching the {target}?", polarity: positive}
    - {text: "Is the robot in contact with the {target}?", polarity: positive}
    - {text: "Is the gripper touching the {target}?", polarity: positive}
    - {text: "Is the robotic gripper clear of the {target}?", polarity: negative}
  cube_touching_cube:
    - {text: "Is the {a} touching the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} touching?", polarity: positive}
    - {text: "Is the {a} in contact with the {b}?", polarity: positive}
    - {text: "Does the {a} touch the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} touching each other?", polarity: positive}
    - {text: "Are the {a} and the {b} in contact?", polarity: positive}
    - {text: "Is the {a} pressed against the {b}?", polarity: positive}
    - {text: "Is the {a} right up against the {b}?", polarity: positive}
    - {text: "Are the {a} and the {b} apart?", polarity: negative}
  cube_on_cube:
    - {text: "Is the {a} on top of the {b}?", polarity: positive}
    - {text: "Is the {a} stacked on the {b}?", polarity: positive}
    - {text: "Is the {a} resting on the {b}?", polarity: positive}
    - {text: "Is the {a} sitting on top of the {b}?", polarity: positive}
    - {text: "Has the {a} been stacked on top of the {b}?", polarity: positive}
    - {text: "Is the {a} placed on the {b}?", polarity: positive}
  gripper_closer_to_cube:
    - {text: "Is the robotic gripper closer to the {target}?", polarity: positive}
    - {text: "Did the robot get closer to the {target}?", polarity: positive}
    - {text: "Has the robotic gripper moved closer to the {target}?", polarity: positive}
    - {text: "Is the gripper nearer to the {target} than before?", polarity: positive}
    - {text: "Did the robotic gripper approach the {target}?", polarity: positive}
    - {text: "Has the distance between the gripper and the {target} decreased?", polarity: positive}
    - {text: "Did the robotic gripper fail to get closer to the {target}?", polarity: negative}
  cube_closer_to_cube:
    - {text: "Are the {a} and the {b} closer together?", polarity: positive}
    - {text: "Did the {a} get closer to the {b}?", polarity: positive}
    - {text: "Has the distance between the {a} and the {b} decreased?", polarity: positive}
    - {text: "Are the {a} and the {b} nearer to each other now?", polarity: positive}
    - {text: "Did the {a} and the {b} move closer together?", polarity: positive}
    - {text: "Is the {a} closer to the {b} than before?", polarity: positive}
    - {text: "Did the {a} and the {b} fail to get closer together?", polarity: negative}
