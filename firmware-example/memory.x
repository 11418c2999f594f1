/* MPS2 AN386 (Cortex-M4F) and AN385 (Cortex-M3): 4 MiB code memory, 4 MiB SRAM. The top MiB
   of the code memory (0x00300000) is left out of the image: `lp3 pil` loads the model there
   for the `pil` firmware (firmware_example::PIL_MODEL_ADDR). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 3M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
