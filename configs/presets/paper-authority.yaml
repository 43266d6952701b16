# NOT THE REAL RIG. The Feedback 33-220 with the main rotor's thrust authority doubled, so
# that the paper's 50 % loss of effectiveness at pitch 0 is recoverable (on the real rig the
# largest recoverable loss at pitch 0 is about 20 %: holding the beam level takes 78 % of the
# main rotor's thrust). The paper most likely evaluated the manual's polynomials outside their
# valid range, which gave its rotor this kind of authority. Use it only to reproduce the
# paper's simulation 1 as printed.
plant:
  preset: feedback-33-220
  description: >-
    NOT THE REAL RIG: feedback-33-220 with the main rotor's thrust scaled x2, so that the
    paper's 50 % loss of effectiveness is recoverable at pitch 0.
  main:
    thrust_scale: 2.0
