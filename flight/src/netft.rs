//! ATI Net F/T raw data transfer (RDT) wire codec.
