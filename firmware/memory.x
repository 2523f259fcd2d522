/* QEMU `-machine mps2-an386` (Arm MPS2 AN386, Cortex-M4F), as cortex-m-rt's link.x expects.
 * 0x0000_0000: ZBT SSRAM1, 4 MiB, holds code and the vector table (the "flash");
 * 0x2000_0000: ZBT SSRAM2/3, 4 MiB, data, bss and the stack. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
