"""The SWIFT-format HDF5 files behind `jaxsph.io`: layout, readers, writers."""
