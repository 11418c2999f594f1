//! Bakes an rpath to MuJoCo's shared library (the folder `cargo xtask setup` fills, named in
//! `.cargo/config.toml` `[env]`), so `lp3` and the tests run without `LD_LIBRARY_PATH`.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
