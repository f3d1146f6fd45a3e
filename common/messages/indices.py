"""The index conventions of every per-foot, per-contact and per-joint message array."""

# Side indices used in every per-foot array, here and in common/robot.py.
LEFT = 0
RIGHT = 1
SIDES = ("left", "right")

# Contact point order in every per-contact array: (left toe, left heel, right toe, right heel).
CONTACT_POINTS = ("left_toe", "left_heel", "right_toe", "right_heel")

NQ = 17  # free joint (7) + 5 joints per leg
NV = 16
NU = 10  # 5 motors per leg
