# Robot model identified by `delay-comp identify` from /tmp/w5/heavy/excite
system: unicycle
delays: [0.241230642, 0.598045226]
inputs:
- {name: omega, gain: 0.542253, tau: 0.0458644}
- {name: v, gain: 0.967795, tau: 0.0809034}
identified:
  command: delay-comp identify /tmp/w5/heavy/excite --robot-model-out results/physics/approach/heavy/husky_heavy_model.yaml
  bag: /tmp/w5/heavy/excite
  command_period_s: 0.01
  command_times: stamps
  odometry_samples: 4000
  inputs:
    omega:
      source: pose
      fit_r2: 0.7670518478463502
      delay:
        value: 0.24123064176579456
        std: 0.006229126803303872
        interval_95: [0.22721734187389547, 0.2510732402338283]
      gain:
        value: 0.5422533130124192
        std: 0.05762813601395908
        interval_95: [0.4143301348065317, 0.6413229595740859]
      tau:
        value: 0.04586444660494335
        std: 0.012983548597361462
        interval_95: [0.02408721047270307, 0.07313934422065407]
      not_identified: ['max_rate of omega: not identified: a limit near 27.9 rad/s^2
          fits no better than none (within the noise of the measurements); record
          steps, larger and more of them, or a longer run', 'max_value of omega: not
          excited: the commands never went beyond +/- 1 rad/s and the robot followed;
          record commands larger than 1 rad/s (where safe)']
    v:
      source: pose
      fit_r2: 0.7939074794355687
      delay:
        value: 0.5980452256080051
        std: 0.014218897728240837
        interval_95: [0.577778273800632, 0.627468428157164]
      gain:
        value: 0.967794857886932
        std: 0.07354739104415732
        interval_95: [0.8225063839898065, 1.0986724386474265]
      tau:
        value: 0.08090340878282115
        std: 0.017939652131479748
        interval_95: [0.042203212139919906, 0.11477968110578338]
      not_identified: ['max_rate of v: not identified: a limit near 22.5 m/s^2 fits
          no better than none (within the noise of the measurements); record steps,
          larger and more of them, or a longer run', 'max_value of v: not identified:
          a limit near 0.41 m/s fits no better than none (within the noise of the
          measurements); record more large commands, or a longer run']
