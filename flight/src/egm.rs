//! ABB Externally Guided Motion (EGM) wire codec.
