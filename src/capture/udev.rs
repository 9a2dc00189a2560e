//! `mocapd udev-rules`: the rules that give a non-root user the suit's and gloves' ports.

/// What `mocapd udev-rules` prints.
pub const UDEV_RULES: &str = r#"# mocapd: give a non-root user the suit's and gloves' ports.
# Install as /etc/udev/rules.d/70-mocapd.rules (it must sort before 73-seat-late.rules for uaccess), then:
#   sudo udevadm control --reload-rules && sudo udevadm trigger
# and replug the devices. TAG+="uaccess" covers the user at the console; GROUP="plugdev", MODE="0660" covers
# headless and SSH use (add the user to plugdev).

# EXO-1 suit: USB CDC-ACM (1209:0001); keep ModemManager off it.
SUBSYSTEM=="tty", ATTRS{idVendor}=="1209", ATTRS{idProduct}=="0001", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"

# 5DT Data Glove Ultra: hidraw (vendor 5d70).
KERNEL=="hidraw*", SUBSYSTEM=="hidraw", ATTRS{idVendor}=="5d70", TAG+="uaccess", GROUP="plugdev", MODE="0660"

# USB-serial bridges of CyberGlove and OpenGloves boards: CP2102, CH340, FTDI FT232R and FT231X.
SUBSYSTEM=="tty", ATTRS{idVendor}=="10c4", ATTRS{idProduct}=="ea60", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
SUBSYSTEM=="tty", ATTRS{idVendor}=="1a86", ATTRS{idProduct}=="7523", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6001", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="6015", ENV{ID_MM_DEVICE_IGNORE}="1", TAG+="uaccess", GROUP="plugdev", MODE="0660"
"#;
