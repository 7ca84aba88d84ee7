"""The official xArm Python SDK (`xarm-python-sdk`) against robocap's simulated arm.

Run by tests/rig_xarm_sdk.rs, which starts the rig in-process on HOST:502 and HOST:30003 (the
SDK takes only an address; its ports are fixed) and passes HOST as the only argument.

It connects with report_type='real' (the 30003 stream), enables motion, sets mode 4 (joint
velocity) and state 0, reads the state and the joint angles, sends a joint-7 velocity with a
duration and checks that the joint moves, then stops by itself when the duration expires;
then a velocity without duration stopped by set_state(4); the error and warning codes; and the
gripper through the tool RS-485 tunnel (register 124). Every check exits non-zero with a
message naming what failed; the last line printed is `OK ...` on success.
"""

import math
import sys
import time

from xarm.wrapper import XArmAPI

VELOCITY = 0.5  # rad/s
DURATION = 0.6  # s


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", flush=True)
        sys.exit(1)


def wait_for(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.01)
    check(False, f"timed out after {timeout} s waiting for {what}")


def main():
    host = sys.argv[1]
    t0 = time.monotonic()
    # forbid_uds: never take a local controller's Unix socket (/tmp/xarmcontroller_uds_502).
    arm = XArmAPI(host, report_type="real", is_radian=True, forbid_uds=True)
    check(arm.connected, "connected")
    print(f"connected in {time.monotonic() - t0:.2f} s, version {arm.version}", flush=True)
    # The first report makes the SDK switch to protocol id 3; replies must echo it. (`arm.arm`
    # is the SDK's implementation object; it is the only way to see these two.)
    wait_for(lambda: arm.arm.reported, 3, "the report socket")
    wait_for(lambda: arm.arm.arm_cmd.get_protocol_identifier() == 3, 3, "protocol id 3")

    check(arm.motion_enable(enable=True) == 0, "motion_enable")
    check(arm.set_mode(4) == 0, "set_mode(4)")
    check(arm.set_state(0) == 0, "set_state(0)")
    code, state = arm.get_state()
    check(code == 0 and state == 2, f"get_state after set_state(0): code {code}, state {state}")
    wait_for(lambda: arm.mode == 4, 2, "mode 4 in the report stream")

    code, angles = arm.get_servo_angle(is_radian=True)
    check(code == 0 and len(angles) == 7, f"get_servo_angle: code {code}, {angles}")
    a0 = angles[6]

    speeds = [0, 0, 0, 0, 0, 0, VELOCITY]
    code = arm.vc_set_joint_velocity(speeds, is_radian=True, duration=DURATION)
    check(code == 0, f"vc_set_joint_velocity: code {code}")
    time.sleep(0.2)
    code, state = arm.get_state()
    check(code == 0 and state == 1, f"get_state while moving: code {code}, state {state}")
    time.sleep(DURATION + 0.2)
    code, angles = arm.get_servo_angle(is_radian=True)
    a1 = angles[6]
    moved = a1 - a0
    expected = VELOCITY * DURATION
    check(code == 0 and abs(moved - expected) < 0.05,
          f"joint 7 moved {moved:.3f} rad, expected {expected:.3f} (code {code})")
    time.sleep(0.3)
    code, angles = arm.get_servo_angle(is_radian=True)
    check(abs(angles[6] - a1) < 1e-3, f"joint 7 still moving after the duration: {a1} -> {angles[6]}")
    code, state = arm.get_state()
    check(state == 2, f"state after the duration expired: {state}")
    # The report stream (30003) agrees with register 42.
    wait_for(lambda: abs(arm.angles[6] - a1) < 1e-3, 1, "the reported joint 7 angle")

    code = arm.vc_set_joint_velocity(speeds, is_radian=True)
    check(code == 0, f"vc_set_joint_velocity without duration: code {code}")
    time.sleep(0.3)
    check(arm.set_state(4) == 0, "set_state(4)")
    code, state = arm.get_state()
    check(state == 4, f"state after set_state(4): {state}")
    _, angles = arm.get_servo_angle(is_radian=True)
    a2 = angles[6]
    check(a2 - a1 > 0.1, f"joint 7 moved {a2 - a1:.3f} rad in 0.3 s at {VELOCITY} rad/s")
    time.sleep(0.2)
    _, angles = arm.get_servo_angle(is_radian=True)
    check(abs(angles[6] - a2) < 1e-3, "joint 7 stopped by set_state(4)")
    code = arm.vc_set_joint_velocity(speeds, is_radian=True)
    check(code != 0, "a velocity command while stopped is refused")

    code, (err, warn) = arm.get_err_warn_code()
    check(code == 0 and err == 0 and warn == 0, f"get_err_warn_code: {code} {err} {warn}")
    check(arm.clean_error() == 0, "clean_error")

    # The gripper on the tool RS-485 bus, tunnelled through register 124: it opens to 70 mm
    # (700 pulses), then closing to 40 mm stops on the container, wider than 40 mm.
    check(arm.set_gripper_enable(True) == 0, "set_gripper_enable")
    code, p0 = arm.get_gripper_position()
    check(code == 0 and p0 is not None, f"get_gripper_position: code {code}, {p0}")
    check(arm.set_gripper_position(700, wait=False) == 0, "set_gripper_position(700)")
    wait_for(lambda: abs(arm.get_gripper_position()[1] - 700) < 10, 5, "the gripper open at 700")
    check(arm.set_gripper_position(400, wait=False) == 0, "set_gripper_position(400)")
    wait_for(lambda: arm.get_gripper_position()[1] < 690, 3, "the gripper closing")
    time.sleep(1.5)
    _, p1 = arm.get_gripper_position()
    check(p1 > 450, f"the gripper closed to {p1} pulses through the container")

    arm.disconnect()
    print(f"OK joint7 {a0:.3f} -> {a1:.3f} -> {a2:.3f} rad, gripper {p0} -> 700 -> {p1}", flush=True)


if __name__ == "__main__":
    main()
