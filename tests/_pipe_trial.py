"""One shared-autonomy trial by a person in the pipe window, through the public API.

``python tests/_pipe_trial.py OUT.npz MAX_STEPS COUNTDOWN``: the DS tracks shipped
demonstration 0 with a reference whose performance is low everywhere (so eq. 6 slows it
and the LED is red), under shared autonomy (eq. 7-9, Table I); prints the window pixels
of the wrist handle and of the LED, runs :func:`run_human_trial` (printing
``recording`` at its first step), saves the result and
keeps the window open until a line arrives on stdin.
"""

import sys

import numpy as np

import lopal_envs
from lopal import Reference
from lopal.ds import DSPolicy
from lopal.shared_autonomy import SharedAutonomyPolicy
from lopal_envs.pipe.human import human_env, run_human_trial
from lopal_envs.pipe.robot import HANDLE_OFFSET, quat_to_matrix

out, max_steps, countdown = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
demo = lopal_envs.default_demos("lopal/PipeTrace-v0")[0]
poses = demo.poses
reference = Reference(phase=np.linspace(0.0, 1.0, len(poses)), poses=poses,
                      performance=np.zeros(len(poses)),
                      twist=np.gradient(poses, demo.dt, axis=0))
policy = SharedAutonomyPolicy(DSPolicy(reference), speed_feedback=True, substeps=10)
env, user = human_env(pipe=0)
viewer = env.unwrapped.viewer
viewer.wait_ready()
env.reset(seed=0)
tip, quat = env.unwrapped.robot.tip_pose()
handle = viewer.pixel(tip + quat_to_matrix(quat) @ HANDLE_OFFSET)
led = viewer.pixel(env.unwrapped.sim.led_position)
print(f"handle {handle[0]} {handle[1]} led {led[0]} {led[1]}", flush=True)
leds = []  # what the participant saw, step by step (the callbacks of the teaching study)


def on_step(*step):
    if not leds:  # the first step: the countdown is over (the test waits for this line)
        print("recording", flush=True)
    leds.append(step[-1]["led"])


trial = run_human_trial(env, policy, seed=0, max_steps=max_steps, countdown=countdown,
                        mode="lopal", on_reset=lambda obs, info: leds.clear(),
                        on_step=on_step)
trial.meta["red_led_steps"] = leds.count("red")
trial.save(out)
viewer.show_robot(env.unwrapped.robot.joint_state()[0], env.unwrapped.sim.led)
print("saved", flush=True)
sys.stdin.readline()  # the window stays open until the test has looked at it
env.close()
