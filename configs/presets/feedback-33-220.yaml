# Feedback TRMS 33-220, the realistic default plant.
# Numbers: Nguyen-Huu 2007 (UPC thesis, tables 2.1/2.2), with l_cb = 0.26 m (reproduces the
# -37.5 deg rest pitch other sources report; the thesis's 0.13 m gives -53 deg). See
# shared/reference/trms_model.md and docs/plant.md.
plant:
  preset: feedback-33-220
  description: >-
    Feedback TRMS 33-220 (thesis tables, l_cb = 0.26 m). Rotor thrust maps fitted to the
    manual's polynomials inside their valid range |u| <= 1, mapped to the +-2.5 V input range,
    and kept monotone (the manual's tail polynomial is not).
  l_m: 0.24
  l_t: 0.25
  l_b: 0.26
  l_cb: 0.26
  r_ms: 0.155
  r_ts: 0.10
  m_mr: 0.228
  m_m: 0.0145
  m_tr: 0.206
  m_t: 0.0155
  m_cb: 0.068
  m_b: 0.022
  m_ms: 0.225
  m_ts: 0.165
  f_v: 0.00545371
  f_h: 0.0095
  g: 9.81
  input_limit_v: 2.5
  rotor_slope_min_n_per_v: 0.01
  tail:
    # F(+1) = 0.232 N, F(-1) = -0.985 N as the manual; slope at +2.5 V: 0.026 N/V.
    kind: split_quadratic
    a: 0.40
    b_pos: -0.168
    b_neg: 0.585
    full_scale_v: 2.5
    speed_full_scale_rad_s: 427.0   # Tastemirov et al. 2017
    time_constant_s: 0.3842
    inertia_kg_m2: 1.6543e-5
  main:
    # F(+1) = 0.826 N, F(-1) = -0.526 N as the manual; holding pitch 0 takes 0.645 N (78 %).
    kind: split_quadratic
    a: 0.73
    b_pos: 0.096
    b_neg: -0.204
    full_scale_v: 2.5
    speed_full_scale_rad_s: 282.0   # Tastemirov et al. 2017
    time_constant_s: 1.432
    inertia_kg_m2: 2.65e-5
