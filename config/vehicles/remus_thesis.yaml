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
