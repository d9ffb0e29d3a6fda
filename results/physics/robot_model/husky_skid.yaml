# Robot model identified by `delay-comp identify` from /tmp/husky_excite_bag
system: unicycle
delays: [0.253296447, 0.603364048]
inputs:
- {name: omega, gain: 0.545326, tau: 0.0219075}
- {name: v, gain: 0.911832, tau: 0.0556937}
identified:
  command: delay-comp identify /tmp/husky_excite_bag --robot-model-out results/physics/robot_model/husky_skid.yaml
    --model-plot results/physics/robot_model/identify_fit.png --json results/physics/robot_model/identify.json
  bag: /tmp/husky_excite_bag
  command_period_s: 0.01
  command_times: stamps
  odometry_samples: 6000
  inputs:
    omega:
      source: pose
      fit_r2: 0.8135049250100757
      delay:
        value: 0.2532964468048634
        std: 0.0036010393393313767
        interval_95: [0.24195511103418288, 0.2580915024326549]
      gain:
        value: 0.5453255667626419
        std: 0.044985113303914845
        interval_95: [0.4508306646294345, 0.6324313234265292]
      tau:
        value: 0.021907538928737032
        std: 0.005114583584803644
        interval_95: [0.012160789920387568, 0.03307755259579154]
      not_identified: ['max_rate of omega: not identified: a limit near 29.1 rad/s^2
          fits no better than none (within the noise of the measurements); record
          steps, larger and more of them, or a longer run', 'max_value of omega: not
          excited: the commands never went beyond +/- 1 rad/s and the robot followed;
          record commands larger than 1 rad/s (where safe)']
    v:
      source: pose
      fit_r2: 0.8053788406893303
      delay:
        value: 0.6033640476427888
        std: 0.005143166644767133
        interval_95: [0.5953853322809174, 0.6158517371698459]
      gain:
        value: 0.9118321103810545
        std: 0.05358796516451794
        interval_95: [0.8080434748849175, 1.0163289158435418]
      tau:
        value: 0.055693734472720066
        std: 0.014228898146147898
        interval_95: [0.027821995114783074, 0.08271910771034605]
      not_identified: ['max_rate of v: not identified: a limit near 50.3 m/s^2 fits
          no better than none (within the noise of the measurements); record steps,
          larger and more of them, or a longer run', 'max_value of v: not excited:
          the commands never went beyond +/- 0.5 m/s and the robot followed; record
          commands larger than 0.5 m/s (where safe)']
