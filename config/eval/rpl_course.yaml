# The paper's whole-course table (Forward / Backward N/10) in the MuJoCo sim-to-sim: RPL's
# course (terrain rpl_course), 10 seeds each way under the paper's domain randomization (each
# seed another robot), for RPL's released depth student (rpl_sim_course: needs the released
# weights in $RPL_MODELS, see README "Run RPL's released policies"), and FALCON and holosoma's
# FastSAC (blind) as baselines. Forward is the released check (closed_loop_check.py: from the
# spawn up the stairs, over the stones, PASS past x 5.8 within 25 s); backward the way back, walking backward from
# the far-left platform down to the floor (PASS past x 0.5 within 25 s). The course has no
# levels, and its own legs and time: the sweep's levels, goal and time_limit do not apply.
#   rpl-eval --sweep rpl_course --out runs/eval-rpl-course
# Without the released weights: --set 'sweep.profiles=[falcon_sim, holosoma_sim]'.
sweep:
  name: rpl_course
  profiles: [rpl_sim_course, falcon_sim, holosoma_sim]
  families: [rpl_course]
  levels: [0.0]
  seeds: 10
  directions: [forward, backward]
  speed: 0.5         # m/s (the released check's 5 presses of w)
  randomization: true
