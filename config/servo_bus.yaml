# Dynamixel X-series servo bus of the 4-cable robot (cdpr_ros.hardware.dynamixel_bus).
# Not a node parameter file: the bus driver reads it. SI units; cable order, cable 1 first.
port: /dev/ttyUSB0        # U2D2 or another RS-485 adapter (set its FTDI latency_timer to 1 ms)
baudrate: 1000000         # bit/s; must match the drives' Baud Rate(8) (value 3 = 1 Mbps)
model: XM430-W350         # checked against the model number each drive answers a ping with
ids: [1, 2, 3, 4]         # drive id per cable
torque_constant: 1.78     # N m/A at the output shaft: stall 4.1 N m / 2.3 A at 12 V (e-manual);
                          # calibrate on the bench (a known mass on a drum) for better
current_limit: 0.5        # A, the largest |Goal Current| sent: 0.89 N m, 17.8 N on a 0.05 m drum
hold_current: 0.5         # A, current limit of the hold (current-based position mode)
drum_radius: 0.05         # m, one for all cables or a list per cable
directions: [1, 1, 1, 1]  # +1: a positive (CCW) drive turn winds the cable in
return_delay_us: 0        # Return Delay Time(9) set at open (factory 500 us; null: leave it)
latency_timer_ms: 16      # the adapter's latency timer: a reply is awaited 2 x this + 2 ms
