# Numbers printed in El-Shaer & Bajodah, used ONLY as the "paper" column of `dob reproduce`.
# Nothing in dob-env computes from these or is fitted to them.
L0: [154.62, 5.99, 0.893, -4.648, -245.985]          # §5, pole placement at {-8,-12,-18,-24,-34}
Q_num: [1.353e+6, -1.136e+6, 1.914e+8]                   # (39)
Q_den: [1.0, 242.9, 2.6e+4, 1.596e+6, 2.353e+7, 1.914e+8] # (39)
cutoff_hz: 13.0                                       # text after (39)
objective: 0.36                                       # §5.1, value of (38) at the paper's L
table1:                                               # Table 1, NLP (fmincon) column
  wu_t: 0.986        # text after (39) says 0.987
  wp_s: 1.48
  max_re_eig: -8.4
table1_sdp: {wu_t: 1.41, wp_s: 1.45, max_re_eig: -7.78}
table1_nonsmooth: {wu_t: 1.32, wp_s: 1.14, max_re_eig: -11.96}
rms:                                                  # §5.2
  case1: {dob: 0.0482, none: 0.0744}
  case2: {dob: 0.0483, none: 0.0754}
