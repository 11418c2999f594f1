//! Bakes two paths that `cargo xtask setup` fills (both set in `.cargo/config.toml` `[env]`):
//! an rpath to MuJoCo's shared library, so binaries run without `LD_LIBRARY_PATH`, and the
//! dm_control suite directory the task models are loaded from.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-env-changed=LP3_SUITE_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
