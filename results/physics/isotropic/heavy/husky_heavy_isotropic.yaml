# Robot model identified by `delay-comp identify` from /tmp/heavy_iso_excite
system: unicycle
delays: [0.241490103, 0.588569975]
inputs:
- {name: omega, gain: 1.11165, tau: 0.0296203, max_rate: 24.6336}
- {name: v, gain: 0.923607, tau: 0.0501904, max_rate: 17.08}
icr_offset: 0.137258
identified:
  command: delay-comp identify /tmp/heavy_iso_excite --robot-model-out results/physics/isotropic/heavy/husky_heavy_isotropic.yaml
    --json results/physics/isotropic/heavy/identify.json
  bag: /tmp/heavy_iso_excite
  command_period_s: 0.01
  command_times: stamps
  odometry_samples: 6000
  inputs:
    omega:
      source: pose
      fit_r2: 0.9900092504070549
      delay:
        value: 0.24149010298602114
        std: 0.0012964202301687987
        interval_95: [0.23835084824669137, 0.24335761495990005]
      gain:
        value: 1.111651634629456
        std: 0.005460407149061736
        interval_95: [1.100550479883935, 1.120942100152606]
      tau:
        value: 0.029620262930529346
        std: 0.0020152734270778906
        interval_95: [0.026041485389313855, 0.03415529342946175]
      max_rate:
        value: 24.63357413309653
        std: 2.1724371888047904
        interval_95: [20.623667913311767, 29.395620338168087]
      not_identified: ['max_value of omega: not excited: the commands never went beyond
          +/- 1 rad/s and the robot followed; record commands larger than 1 rad/s
          (where safe)']
    v:
      source: pose
      fit_r2: 0.9875738728940212
      delay:
        value: 0.588569974731193
        std: 0.010867900863582844
        interval_95: [0.5655822290951932, 0.6002314894279284]
      gain:
        value: 0.9236065937035152
        std: 0.007682974847051233
        interval_95: [0.9113020335627372, 0.9394686721472039]
      tau:
        value: 0.050190440153786875
        std: 0.0037047727270156585
        interval_95: [0.044913726027684495, 0.058343073103915025]
      max_rate:
        value: 17.08004435096678
        std: 2.8421356693803492
        interval_95: [12.568549249581851, 23.45749790123286]
      not_identified: ['max_value of v: not excited: the commands never went beyond
          +/- 0.5 m/s and the robot followed; record commands larger than 0.5 m/s
          (where safe)']
  icr_offset:
    value: 0.1372581773467179
    std: 0.003428049673161809
    interval_95: [0.13067695164309276, 0.14435996752962427]
    fit_r2: 0.8924727107962879
    note: null
