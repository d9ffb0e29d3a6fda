# Robot model identified by `delay-comp identify` from /tmp/iso_excite_bag
system: unicycle
delays: [0.244234288, 0.591436609]
inputs:
- {name: omega, gain: 1.09618, tau: 0.021372, max_rate: 29.8064}
- {name: v, gain: 0.919632, tau: 0.0371915, max_rate: 20.2769}
icr_offset: 0.12134
identified:
  command: delay-comp identify /tmp/iso_excite_bag --robot-model-out results/physics/isotropic/husky_isotropic.yaml
    --model-plot results/physics/isotropic/identify_fit.png --json results/physics/isotropic/identify.json
  bag: /tmp/iso_excite_bag
  command_period_s: 0.01
  command_times: stamps
  odometry_samples: 6000
  inputs:
    omega:
      source: pose
      fit_r2: 0.9925485624959823
      delay:
        value: 0.24423428756707077
        std: 0.0006942416108620925
        interval_95: [0.24276066560337597, 0.24554271984841256]
      gain:
        value: 1.0961827158129043
        std: 0.004195112075524175
        interval_95: [1.087811090944879, 1.1043048128655337]
      tau:
        value: 0.021371952883664124
        std: 0.0008179278307591805
        interval_95: [0.019701312337291627, 0.022877519051675777]
      max_rate:
        value: 29.806426020242807
        std: 1.7581034576878036
        interval_95: [26.351173506889495, 33.395456613421096]
      not_identified: ['max_value of omega: not excited: the commands never went beyond
          +/- 1 rad/s and the robot followed; record commands larger than 1 rad/s
          (where safe)']
    v:
      source: pose
      fit_r2: 0.9896600870980483
      delay:
        value: 0.5914366085518303
        std: 0.002465106343030727
        interval_95: [0.5868451891205286, 0.5959289858991963]
      gain:
        value: 0.919632476935159
        std: 0.007008574979396664
        interval_95: [0.9066777456746635, 0.9332952554753131]
      tau:
        value: 0.0371914705426539
        std: 0.0021923575702757162
        interval_95: [0.03224064308470034, 0.040755752215766994]
      max_rate:
        value: 20.27690447406724
        std: 5.4639867215858136
        interval_95: [10.13978899840632, 30.507324935043542]
      not_identified: ['max_value of v: not excited: the commands never went beyond
          +/- 0.5 m/s and the robot followed; record commands larger than 0.5 m/s
          (where safe)']
  icr_offset:
    value: 0.1213395727066585
    std: 0.0034132278692630847
    interval_95: [0.11435256180070817, 0.12784186198267447]
    fit_r2: 0.8357611802492948
    note: null
