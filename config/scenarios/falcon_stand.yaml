# The shared reference case falcon stand: stance for 5 s.
scenario:
  name: falcon_stand
  segments:
    - {duration: 5.0, gait: stance}
