fn main() {
    println!("rov-agent: not built yet");
}
