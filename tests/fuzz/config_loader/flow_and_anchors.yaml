# Flow style, anchors and aliases, a merge key and a tag: YAML the loader must refuse or take
# with a placed error, never crash on.
loop: &loop {rate_hz: 10000, clock: timer}
copy: *loop
feedback: {<<: *loop, pid: {kp: !!float 5.9e5, kd: [1, 2]}}
