//! The names a scenario may give the parts of a session that live elsewhere: local drivers and
//! devices (on the server's host, over shared memory) and ROS 2 namespaces (behind the server's
//! ROS 2 bridge, which stands in for their driver under a local name of its own).

/// Local process names: what a scenario's `slave.driver` or `master.device` may say. They
/// become parts of iceoryx2 service names, hence the small alphabet.
pub fn check_name(name: &str) -> Result<(), String> {
    let ok =
        !name.is_empty() && name.len() <= 64 && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(format!("{name:?} is not a local device or driver name: use 1–64 letters, digits, '-' or '_'"))
    }
}

/// What a local process on the server's host is to a session: the arm driver of its slave,
/// or the haptic device of its master.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    Driver,
    Device,
}

impl Role {
    /// The word its node and service names use.
    pub fn word(self) -> &'static str {
        match self {
            Role::Driver => "arm",
            Role::Device => "device",
        }
    }

    /// The node name a driver or device process of this `name` uses (how its death is told).
    pub fn node_name(self, name: &str) -> String {
        format!("teleop-{}-{name}", self.word())
    }
}

/// A local driver or device one session uses: no two sessions use the same.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Claim {
    pub role: Role,
    pub name: String,
}

/// What every ROS 2 gateway's local name starts with; local drivers and devices may not.
pub const GATEWAY_PREFIX: &str = "ros2-";

/// The local name under which the ROS 2 bridge stands in for the driver of the arm or device
/// at ROS 2 `namespace` (`/lab/wam` → `ros2-lab-wam`).
pub fn gateway_name(namespace: &str) -> String {
    format!("{GATEWAY_PREFIX}{}", namespace.trim_end_matches('/').replace('/', "-").trim_start_matches('-'))
}

/// Whether a local driver or device name is a gateway's.
pub fn is_gateway(local_name: &str) -> bool {
    local_name.starts_with(GATEWAY_PREFIX)
}

/// Whether `token` is one part of a ROS 2 name: letters, digits and underscores, not starting
/// with a digit, no double underscore (the rules of `rcl_validate_topic_name`, as ros2-client
/// applies them).
fn is_ros2_token(token: &str) -> bool {
    token.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
        && token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !token.contains("__")
}

/// Checks an absolute ROS 2 namespace (`/teleop`, `/lab/mtm_left`) that topics go under.
pub fn check_ros2_topic_namespace(namespace: &str) -> Result<(), String> {
    let Some(rel) = namespace.strip_prefix('/').filter(|r| !r.is_empty()) else {
        return Err(format!("{namespace:?} is not an absolute ROS 2 namespace (like \"/wam\")"));
    };
    if !rel.split('/').all(is_ros2_token) {
        return Err(format!(
            "{namespace:?} is not a ROS 2 namespace: use /-separated parts of letters, digits and '_', \
             each starting with a letter or '_', without '__'"
        ));
    }
    Ok(())
}

/// Checks a scenario's `master.ros2` or `slave.ros2`: an absolute ROS 2 namespace (`/wam`,
/// `/lab/mtm_left`) whose topics ROS 2 accepts and whose gateway name fits the local path.
pub fn check_ros2_namespace(namespace: &str) -> Result<(), String> {
    check_ros2_topic_namespace(namespace)?;
    check_name(&gateway_name(namespace)).map_err(|_| format!("{namespace:?} is too long (60 bytes at most)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_names_and_gateway_names() {
        assert!(check_name("wam-left_0").is_ok());
        for bad in ["", "a b", "wam/left", &"x".repeat(65), "é"] {
            assert!(check_name(bad).is_err(), "{bad:?}");
        }
        assert_eq!(gateway_name("/lab/wam"), "ros2-lab-wam");
        assert!(is_gateway(&gateway_name("/wam")) && !is_gateway("wam"));
    }

    #[test]
    fn ros2_namespaces_follow_the_ros2_rules() {
        for ok in ["/wam", "/lab/mtm_left", "/_private", "/a1/b2"] {
            assert!(check_ros2_namespace(ok).is_ok(), "{ok}");
        }
        for bad in
            ["wam", "/", "", "/wam/", "//wam", "/1wam", "/a b", "/a__b", "/wam-left", &format!("/{}", "x".repeat(60))]
        {
            assert!(check_ros2_namespace(bad).is_err(), "{bad:?}");
        }
    }
}
