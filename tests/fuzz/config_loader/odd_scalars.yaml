loop:
  rate_hz: .nan
  rx_phase_us: -.inf
can: {interface: "vcan0\0", node_id: 0x7f, fd: yes}
learning: {enabled: ~, save_interval_s: 1e999}
control: {socket: '', group: 12}
