# remus_thesis with Muud = +6.15, the sign Appendix A.1 prints. With the fin lift and moment of
# opposite sign the zero dynamics of the depth output are stable (minimum phase), which is what
# the chapter-4 feedback-linearising laws need; the chapter-3 gains are then not reproduced.
profile: remus_min_phase
description: remus_thesis with Muud = +6.15 as Appendix A.1 prints it (minimum phase; chapter 4)
# Rated depth of the REMUS 100 (Hydroid): depth readings, estimates and setpoints beyond it are
# refused as implausible (docs/bad_input.md).
max_depth: {value: 100, unit: m}
coefficients:
  m:     {value: 30.48, unit: kg}
  Iy:    {value: 3.45,  unit: kg m^2}
  u:     {value: 2.0,   unit: m/s}
  Zw:    {value: -66.6, unit: kg/s}
  Zq:    {value: -9.67, unit: kg m/s}
  Zwdot: {value: -35.5, unit: kg}
  Xudot: {value: -0.93, unit: kg}
  Mw:    {value: 30.7,  unit: kg m/s}
  Mq:    {value: -6.87, unit: kg m^2/s}
  Mqdot: {value: -4.88, unit: kg m^2}
  Zuud:  {value: -6.15, unit: N/rad}
  Muud:  {value: 6.15, unit: N m/rad}
