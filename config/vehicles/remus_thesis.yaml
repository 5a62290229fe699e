# REMUS diving-plane coefficients of thesis Appendix A.1, with the signs that reproduce the
# chapter-3 designs (see docs/model.md and shared/design/thesis_model_notes.md):
# Zw and Muud are negative although A.1 prints |Zw| and +Muud. Both fin derivatives negative
# (a tail fin behind the centre of gravity): the depth output is NON-minimum phase, so the
# chapter-4 normal-form laws must not be used on this profile.
profile: remus_thesis
description: Thesis Appendix A.1 with the signs pinned by chapter 3 (non-minimum phase)
# Rated depth of the REMUS 100 (Hydroid): depth readings, estimates and setpoints beyond it are
# refused as implausible (docs/bad_input.md).
max_depth: {value: 100, unit: m}
# The REMUS 100 stern-plane actuator (issue 10). The sim applies it only with its parameter
# `actuator: profile`; the laws read it from the nominal profile.
# - angle_limit 0.2374 rad = 13.6 deg: Prestero (2001), "Verification of a six-degree of
#   freedom simulation model for the REMUS autonomous underwater vehicle", MIT/WHOI thesis.
# - time_constant 0.1 s: Fossen's REMUS 100 model (PythonVehicleSimulator / MSS remus100.py,
#   T_delta = 0.1 s, a first-order stern-plane lag).
# - rate_limit 0.5 rad/s: an ASSUMPTION. Neither source states a fin rate limit (MSS models
#   the fin as a pure lag) and no published REMUS 100 value was found; 0.5 rad/s (29 deg/s)
#   is the value issue 10 prescribes in that case. Replace it with a measured one.
actuator:
  angle_limit:   {value: 0.2374, unit: rad}
  rate_limit:    {value: 0.5,    unit: rad/s}
  time_constant: {value: 0.1,    unit: s}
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
  Muud:  {value: -6.15, unit: N m/rad}
