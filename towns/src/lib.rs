//! Road networks, the procedural town generator, the Town1/Town2 presets, layout files and routes.
#![warn(missing_docs)]
