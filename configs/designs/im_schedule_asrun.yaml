kind: reference_schedule
realization: tf2ss
problem:
  plant:
    m: 0.25
    l: 0.5
    b: 0.001
    k: 0.1
    g: 9.81
    K_N: 1.0
    K_N_nominal: 1.0
    r_K: 0.75
  controller:
    num:
    - 12.5
    - 5.0
    den:
    - 0.25
    - 1.0
  exo:
    integrator_order: 1
    integrator_amplitude: 100.0
    modes:
    - omega: 31.41592653589793
      zeta: 0.002
      amplitude: 500.0
    - omega: 4.71238898038469
      zeta: 0.0
      amplitude: 500.0
  weight:
    gain: 0.5
    zero: 12.566370614359172
    pole: 0.5
    omega: 31.41592653589793
    zeta: 0.002
    num_damping: 0.8
    den_damping: 1.5
  band_hz:
  - 0.1
  - 8.0
  gamma: 2.0
  sigma_s: 8.0
  initial_poles:
  - -8.0
  - -12.0
  - -18.0
  - -24.0
  - -34.0
  - -40.0
  - -50.0
  max_pole_magnitude: 201.06192982974676
  sampled:
    dt: 0.001
    observer_hold: foh
    w_hat_lookahead: 0.0005
    stability:
    - - 1.75
      - 3
    - - 0.25
      - 3
    - - 1.75
      - 0
    - - 0.25
      - 0
    stability_margin: 0.0002
    wu_t_model: both
  solver:
    starts: 4
    seed: 0
    max_iterations: 300
    max_exchange: 6
    refine: 3
    band_points: 160
    wide_points: 700
    wide_range_rad_s:
    - 0.01
    - 100000.0
    wu_t_margin: 0.001
    pole_margin: 0.001
    pole_cap: 6283.185307179586
    ftol: 1.0e-10
freqs_hz:
- 0.5
- 0.625
- 0.75
- 0.875
- 1.0
- 1.125
- 1.25
- 1.375
- 1.5
- 1.625
- 1.75
- 1.875
- 2.0
coords:
- - 3.3355114314366103
  - 6.400324488819225
  - 2.9745761956147283e-05
  - 8.860872098390875e-10
  - 0.019017994015299522
  - 0.0
  - 3.2221714268625683
- - 3.339180218306762
  - 6.400152964683413
  - 0.0
  - 2.41128388646349e-09
  - 0.0617210406793544
  - 3.609035265535634e-06
  - 3.2221714268625683
- - 3.3337933572333758
  - 6.400404586530029
  - 5.609303673764291e-10
  - 0.09600592301453796
  - 0.0
  - 0.09600053588433223
  - 3.222171426862565
- - 3.3337292655198727
  - 6.400407571740657
  - 2.7850382668838564e-10
  - 0.14510796457116143
  - 0.0
  - 0.1451010485625888
  - 3.222171426862569
- - 3.333656083593301
  - 6.400410980102865
  - 4.478566469790996e-09
  - 0.19898426659369925
  - 0.0
  - 0.19898074385353368
  - 3.2221714268625674
- - 3.3335681210068273
  - 6.400415076511488
  - 1.8253086907969556e-10
  - 0.2563840067686459
  - 0.0
  - 0.2563825600322363
  - 3.222171426862569
- - 3.33345777104787
  - 6.40042021496453
  - 4.292517492185781e-09
  - 0.3160763435707926
  - 0.0
  - 0.31607277859720684
  - 3.222171426862569
- - 3.3333923175134332
  - 6.400423262532202
  - 1.1542246783160312e-09
  - 0.38169336306731333
  - 0.0
  - 0.3816912852080867
  - 3.2221714268625634
- - 3.3333470091774937
  - 6.4004253720014574
  - 5.204091124931678e-10
  - 0.4504874046474911
  - 0.0
  - 0.4504919099328708
  - 3.2221714268625643
- - 3.333307992640399
  - 6.400427188456467
  - 1.126196038887543e-09
  - 0.5208314848355156
  - 0.0
  - 0.5208360398284075
  - 3.2221714268625665
- - 3.333302840441942
  - 6.400427428316812
  - 1.4214661093115283e-08
  - 0.5935129964876054
  - 0.0
  - 0.5935102348753908
  - 3.222171426862569
- - 3.3333334526722598
  - 6.4004260031469
  - 2.2976330752531956e-08
  - 0.6678145827906257
  - 0.0
  - 0.6678136294762173
  - 3.222171426862568
- - 3.333412621349609
  - 6.400422317192055
  - 2.5882918960499788e-08
  - 0.7436075632758847
  - 0.0
  - 0.7436064067753754
  - 3.2221714268625665
metrics:
- freq_hz: 0.5
  wu_t: 0.9686485524617394
  wp_s: 0.8210987780045
  max_re_eig: -8.007761791933076
  max_abs_eig: 200.86086789991683
  band_objective: 0.29180165129973185
  band_peak_hz: 1.482969775335556
  cutoff_hz: 34.30665344281624
  q_dc: 0.9999999999999989
  stable: true
  feasible: true
  wu_t_sampled: 0.990260555634322
  rho_sampled: 0.9998000000001247
  wu_t_sampled_as_run: 0.9992101305339647
  design: repaired
- freq_hz: 0.625
  wu_t: 0.9706062717703983
  wp_s: 0.820919531483387
  max_re_eig: -8.00777282105107
  max_abs_eig: 200.86086789991714
  band_objective: 0.27152665746395166
  band_peak_hz: 1.6593174439850578
  cutoff_hz: 34.303776434342154
  q_dc: 0.9999999999999993
  stable: true
  feasible: true
  wu_t_sampled: 0.9904371719710351
  rho_sampled: 0.9998000000000011
  wu_t_sampled_as_run: 0.9993431853274513
  design: repaired
- freq_hz: 0.75
  wu_t: 0.9678963384776664
  wp_s: 0.8211644800196369
  max_re_eig: -8.007999997755874
  max_abs_eig: 200.86086789991884
  band_objective: 0.2870021204278929
  band_peak_hz: 0.17538235434034152
  cutoff_hz: 34.308696252931156
  q_dc: 0.9999999999999987
  stable: true
  feasible: true
  wu_t_sampled: 0.9903166589071237
  rho_sampled: 0.9998000000000092
  wu_t_sampled_as_run: 0.9992451221594107
  design: repaired
- freq_hz: 0.875
  wu_t: 0.9679564733537183
  wp_s: 0.8211580924699572
  max_re_eig: -8.007999998884886
  max_abs_eig: 200.8608678999176
  band_objective: 0.36155364796248857
  band_peak_hz: 0.19623798459294195
  cutoff_hz: 34.30907898711478
  q_dc: 1.0000000000000004
  stable: true
  feasible: true
  wu_t_sampled: 0.9903934906837395
  rho_sampled: 0.9997999999999998
  wu_t_sampled_as_run: 0.9993000210718253
  design: repaired
- freq_hz: 1.0
  wu_t: 0.9680262374717634
  wp_s: 0.8211507394585528
  max_re_eig: -8.00799998206784
  max_abs_eig: 200.86086789991688
  band_objective: 0.4313867790232567
  band_peak_hz: 0.19623798459294195
  cutoff_hz: 34.30951678508236
  q_dc: 1.000000000000001
  stable: true
  feasible: true
  wu_t_sampled: 0.9904407692647513
  rho_sampled: 0.9998000000000008
  wu_t_sampled_as_run: 0.999320489962632
  design: repaired
- freq_hz: 1.125
  wu_t: 0.9680988618227486
  wp_s: 0.8211423356074957
  max_re_eig: -8.007999999269193
  max_abs_eig: 200.86086789991717
  band_objective: 0.49418433951982305
  band_peak_hz: 0.21957366658660354
  cutoff_hz: 34.31004010066891
  q_dc: 0.9999999999999991
  stable: true
  feasible: true
  wu_t_sampled: 0.9904001538763508
  rho_sampled: 0.9998000000000011
  wu_t_sampled_as_run: 0.999246247870694
  design: repaired
- freq_hz: 1.25
  wu_t: 0.968165285633162
  wp_s: 0.8211327665980279
  max_re_eig: -8.007999982812757
  max_abs_eig: 200.86086789992083
  band_objective: 0.5486321749463067
  band_peak_hz: 0.23048881678909802
  cutoff_hz: 34.31068959796955
  q_dc: 0.9999999999999987
  stable: true
  feasible: true
  wu_t_sampled: 0.9901968056026464
  rho_sampled: 0.9997999999999594
  wu_t_sampled_as_run: 0.9990000036429287
  design: repaired
- freq_hz: 1.375
  wu_t: 0.9683028305382457
  wp_s: 0.8211230707814621
  max_re_eig: -8.007999995378547
  max_abs_eig: 200.86086789991762
  band_objective: 0.5893955314496365
  band_peak_hz: 0.24574616326535606
  cutoff_hz: 34.31110689523298
  q_dc: 0.9999999999999998
  stable: true
  feasible: true
  wu_t_sampled: 0.9902360088489052
  rho_sampled: 0.999800000000005
  wu_t_sampled_as_run: 0.999000001417689
  design: repaired
- freq_hz: 1.5
  wu_t: 0.9684829708211565
  wp_s: 0.8211128689727463
  max_re_eig: -8.007999997916302
  max_abs_eig: 200.8608678999176
  band_objective: 0.6183218859406908
  band_peak_hz: 0.26269665815885784
  cutoff_hz: 34.31142413616817
  q_dc: 1.0000000000000009
  stable: true
  feasible: true
  wu_t_sampled: 0.99032293043848
  rho_sampled: 0.9998000000000044
  wu_t_sampled_as_run: 0.9990450129306059
  design: repaired
- freq_hz: 1.625
  wu_t: 0.9686895723899074
  wp_s: 0.8211019506737415
  max_re_eig: -8.007999995490778
  max_abs_eig: 200.86086789991754
  band_objective: 0.6372587733765785
  band_peak_hz: 0.28179204115319373
  cutoff_hz: 34.31171536455563
  q_dc: 1.0000000000000002
  stable: true
  feasible: true
  wu_t_sampled: 0.990326805981643
  rho_sampled: 0.999800000000005
  wu_t_sampled_as_run: 0.9990000000038012
  design: repaired
- freq_hz: 1.75
  wu_t: 0.9689546402453968
  wp_s: 0.8210907419644918
  max_re_eig: -8.00799994308445
  max_abs_eig: 200.86086789991754
  band_objective: 0.6457202462929034
  band_peak_hz: 0.3040657446232469
  cutoff_hz: 34.31183391577437
  q_dc: 1.0000000000000004
  stable: true
  feasible: true
  wu_t_sampled: 0.990378609326168
  rho_sampled: 0.9997999999999984
  wu_t_sampled_as_run: 0.9990000000008734
  design: repaired
- freq_hz: 1.875
  wu_t: 0.9692806324215958
  wp_s: 0.8210792740567532
  max_re_eig: -8.007999908002784
  max_abs_eig: 200.86086789991674
  band_objective: 0.6453317180504556
  band_peak_hz: 0.33074559279262594
  cutoff_hz: 34.311769911284706
  q_dc: 1.0000000000000022
  stable: true
  feasible: true
  wu_t_sampled: 0.9904348396141909
  rho_sampled: 0.9997999999999998
  wu_t_sampled_as_run: 0.9990000000008276
  design: repaired
- freq_hz: 2.0
  wu_t: 0.9696829943920724
  wp_s: 0.8210677450661379
  max_re_eig: -8.007999896364801
  max_abs_eig: 200.86086789991703
  band_objective: 0.637254540138332
  band_peak_hz: 0.36416367073770933
  cutoff_hz: 34.31145541062334
  q_dc: 0.9999999999999996
  stable: true
  feasible: true
  wu_t_sampled: 0.9905131545381083
  rho_sampled: 0.9998000000000008
  wu_t_sampled_as_run: 0.9990180716549231
  design: repaired
fallback: nlp_robust_sampled_asrun
source: dob synth --config configs/synthesis/reference_im_asrun.yaml --schedule 0.5:2.0:0.125
  --fallback nlp_robust_sampled_asrun --warm-start im_schedule
