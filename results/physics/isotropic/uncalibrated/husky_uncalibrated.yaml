# Robot model identified by `delay-comp identify` from /tmp/iso_uncal_excite
system: unicycle
delays: [0.247745465, 0.591076531]
inputs:
- {name: omega, gain: 0.588342, tau: 0.0117872, max_rate: 47.5931}
- {name: v, gain: 0.957413, tau: 0.0231199, max_rate: 13.1727}
identified:
  command: delay-comp identify /tmp/iso_uncal_excite --robot-model-out results/physics/isotropic/uncalibrated/husky_uncalibrated.yaml
    --json results/physics/isotropic/uncalibrated/identify.json
  bag: /tmp/iso_uncal_excite
  command_period_s: 0.01
  command_times: stamps
  odometry_samples: 6000
  inputs:
    omega:
      source: pose
      fit_r2: 0.9902865282355173
      delay:
        value: 0.24774546545713025
        std: 0.0012651058803181362
        interval_95: [0.24586634810959282, 0.25077040148423413]
      gain:
        value: 0.5883417211808457
        std: 0.0021920404264298412
        interval_95: [0.5837748821556017, 0.5924075658813535]
      tau:
        value: 0.011787206317560967
        std: 0.0007075169960000921
        interval_95: [0.009926885472066455, 0.012974622189799452]
      max_rate:
        value: 47.59310945605657
        std: 2.2311048665315028
        interval_95: [42.96163898401016, 51.726395269298315]
      not_identified: ['max_value of omega: not excited: the commands never went beyond
          +/- 1 rad/s and the robot followed; record commands larger than 1 rad/s
          (where safe)']
    v:
      source: pose
      fit_r2: 0.9963709388250026
      delay:
        value: 0.5910765312305162
        std: 0.0005331943039428676
        interval_95: [0.5902107919746082, 0.5921154309520379]
      gain:
        value: 0.9574125582813546
        std: 0.0039996516235929905
        interval_95: [0.9492972302650395, 0.9649489086713788]
      tau:
        value: 0.02311986028128166
        std: 0.0012196781425211582
        interval_95: [0.02064674143127096, 0.025216712899807814]
      max_rate:
        value: 13.172748212739307
        std: 1.0142953181928824
        interval_95: [11.258362750832655, 14.97477874139209]
      not_identified: ['max_value of v: not excited: the commands never went beyond
          +/- 0.5 m/s and the robot followed; record commands larger than 0.5 m/s
          (where safe)']
