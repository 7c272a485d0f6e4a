"""The real G1's low-level interface: Unitree SDK2 `unitree_hg` messages over Cyclone DDS.

- `messages`: the LowCmd_ / LowState_ types, declared wire-compatible with Unitree's Cyclone 0.10.x,
- `crc`: the SDK's CRC-32 over the C struct's words,
- `codec`: packed XCDR1 encoding of both messages (what the 500 Hz loops send and receive),
- `channel`: a participant on an explicit interface and domain, raw writers and WaitSet readers,
- `robot_sim`: a MuJoCo G1 that answers on the robot's topics the way the robot does,
- `bridge`: the controller side, the tracker reading LowState and writing LowCmd.
"""
