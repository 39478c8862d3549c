//! The example demonstration set present on first start, so a new user can learn and execute a
//! skill at once: `examples/valve-grip-demos.json`, compiled into the binary, stored once; a marker
//! file keeps a user's deletions deleted across restarts.

use crate::api::demos::new_demos;
use crate::store::Store;
use shared::learning::demo::DemonstrationSet;

const MARKER: &str = ".bundled-demos-installed";

pub fn ensure_bundled_demos(store: &Store) {
    let marker = store.root().join(MARKER);
    if marker.exists() {
        return;
    }
    let set = match DemonstrationSet::bundled() {
        Ok(set) => set,
        Err(e) => {
            tracing::warn!("bundled demonstrations are invalid ({e}); not installed");
            return;
        }
    };
    let demos = new_demos(
        set.demonstrations,
        "valve grip (bundled example)",
        "bundled",
    );
    match store.add_demos(demos) {
        Ok(ids) => {
            tracing::info!("installed {} bundled example demonstrations", ids.len());
            if let Err(e) =
                crate::store::atomic_write(&marker, b"bundled example demonstrations installed\n")
            {
                tracing::warn!("{e}");
            }
        }
        Err(e) => tracing::warn!("cannot install the bundled demonstrations: {e}"),
    }
}
