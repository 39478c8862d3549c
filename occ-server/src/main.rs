fn main() {
    println!("occ-server: not built yet");
}
